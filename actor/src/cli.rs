//! The actor's command line: what the `actor` binary (and a program serving every role)
//! runs.

use crate::run::{run_actor, ActorExit, ActorOptions, SpecMismatch};
use clap::Parser;
use std::ffi::OsString;
use std::time::Duration;

/// An actor process of a proxima run: steps environments with the newest policy it has and
/// publishes rollouts to the run's learner over shared memory. Start it with the same --run
/// as the learner, before or after it.
#[derive(Parser)]
#[command(name = "actor", version)]
pub struct Args {
    /// Run name (the learner's --run)
    #[arg(long)]
    run: String,
    /// This actor's id, 0..N-1 where N is the learner's --actors
    #[arg(long, default_value_t = 0)]
    actor_id: u32,
    /// Seconds to wait for a learner (or for new weights) before giving up
    #[arg(long, default_value_t = 60.0)]
    learner_timeout: f64,
    /// No progress messages
    #[arg(long)]
    quiet: bool,
}

/// Parses `args` (the first one is the program's name) and runs the actor; ends the process
/// with its exit code.
pub fn main(args: impl IntoIterator<Item = impl Into<OsString> + Clone>) -> ! {
    let args = Args::parse_from(args);
    // The run's files (run directory, checkpoints, metrics) are its user's alone, like its
    // shared memory.
    // SAFETY: umask only changes this process's file-creation mask.
    unsafe {
        libc::umask(0o077);
    }
    if !(args.learner_timeout > 0.0 && args.learner_timeout.is_finite()) {
        eprintln!("actor: error: --learner-timeout must be a positive number of seconds");
        std::process::exit(2);
    }
    proxima_protocol::shutdown::install();
    let opts = ActorOptions {
        run: args.run,
        actor_id: args.actor_id,
        learner_timeout: Duration::from_secs_f64(args.learner_timeout),
        quiet: args.quiet,
    };
    let result = run_actor(&opts);
    // The node is closed with run_actor's return; the run's last process removes its files.
    if let Err(e) = proxima_protocol::leave_run(&opts.run) {
        eprintln!("actor {}: {e}", opts.actor_id);
    }
    match result {
        Ok(ActorExit::Stopped) | Ok(ActorExit::Interrupted) => {}
        Err(e) => {
            eprintln!("actor {}: error: {e:#}", opts.actor_id);
            let code = if e.downcast_ref::<SpecMismatch>().is_some() {
                2
            } else {
                1
            };
            std::process::exit(code);
        }
    }
    std::process::exit(0)
}
