//! One program for every role: for a user who brings an environment of their own.
//!
//! proxima's roles (`launch`, `learner`, `actor`) are separate binaries that find an
//! environment by its id in the registry of `proxima_envs`. A user's environment is not
//! built into them; instead the user writes a small program that registers it and then
//! hands over to [`main`], which runs the role named by its first argument, exactly as the
//! role's own binary would:
//!
//! ```no_run
//! # struct MyEnv;
//! # impl MyEnv { fn new() -> Self { MyEnv } }
//! # impl proxima_envs::Env for MyEnv {
//! #   fn spec(&self) -> &proxima_envs::EnvSpec { unimplemented!() }
//! #   fn reset(&mut self, _: Option<u64>) -> &[f32] { unimplemented!() }
//! #   fn step(&mut self, _: proxima_envs::Action<'_>) -> Result<proxima_envs::StepResult<'_>, proxima_envs::EnvError> { unimplemented!() }
//! # }
//! fn main() {
//!     proxima_envs::register("MyEnv-v0", || Box::new(MyEnv::new())).unwrap();
//!     proxima_app::main();
//! }
//! ```
//!
//! `my-program launch --actors 2 --env-id MyEnv-v0` then starts the learner and the actors
//! as `my-program learner ...` and `my-program actor ...`, so every process of the run knows
//! the environment. The learner and the actor are the same code as proxima's binaries.
//!
//! # Layout
//! - [`main`]: the role dispatch.

use std::ffi::OsString;

/// The roles [`main`] serves.
pub const ROLES: &[&str] = &["launch", "learner", "actor"];

/// Runs the role named by the process's first argument with the remaining arguments, and
/// ends the process with its exit code (2 for a missing or unknown role).
pub fn main() -> ! {
    let args: Vec<OsString> = std::env::args_os().collect();
    let program = args
        .first()
        .map(|p| p.to_string_lossy().into_owned())
        .unwrap_or_else(|| "proxima".into());
    let role = args.get(1).map(|r| r.to_string_lossy().into_owned());
    let role_args = |role: &str| -> Vec<OsString> {
        std::iter::once(OsString::from(format!("{program} {role}")))
            .chain(args.iter().skip(2).cloned())
            .collect()
    };
    match role.as_deref() {
        Some("launch") => {
            use clap::Parser;
            let launch_args = proxima_launch::LaunchArgs::parse_from(role_args("launch"));
            match std::env::current_exe() {
                Ok(exe) => proxima_launch::serve_roles_from(exe),
                Err(e) => {
                    eprintln!("{program}: error: cannot find this program's executable: {e}");
                    std::process::exit(1);
                }
            }
            // The run's files are its user's alone, as with the launch binary.
            // SAFETY: umask only changes this process's file-creation mask.
            unsafe {
                libc::umask(0o077);
            }
            std::process::exit(proxima_launch::run(launch_args));
        }
        Some("learner") => proxima_learner::cli::main(role_args("learner")),
        Some("actor") => proxima_actor::cli::main(role_args("actor")),
        Some("-h") | Some("--help") => {
            println!("{}", usage(&program));
            std::process::exit(0);
        }
        Some(other) => {
            eprintln!(
                "{program}: error: unknown role '{other}'; {}",
                usage(&program)
            );
            std::process::exit(2);
        }
        None => {
            eprintln!("{program}: error: no role given; {}", usage(&program));
            std::process::exit(2);
        }
    }
}

fn usage(program: &str) -> String {
    format!(
        "usage: {program} {} [ARGS] (each role's --help lists its flags)",
        ROLES.join("|")
    )
}
