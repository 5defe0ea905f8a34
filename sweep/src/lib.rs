//! `sweep`: hyperparameter search over real runs. Each member of a sweep (a configuration of
//! the search space with one seed) is the real `launch` binary run as a child process, into
//! its own run directory; the results come from each run's own `summary.json`. sweep depends
//! on the configuration crate only (libtorch-free) and never on the other roles.
//!
//! # Layout
//! - [`space`]: grid values, random distributions ([`space::Distribution`]), seed lists, and
//!   their expansion into configurations ([`space::Space::configurations`]).
//! - [`spec`]: the command line ([`spec::SweepArgs`]), the `--file` TOML format, how they merge
//!   ([`spec::resolve`]) and the resolved [`spec::SweepSpec`] that `sweep.toml` records; names
//!   and values are checked by the configuration code that launch runs.
//! - [`runner`]: the members, their launch children (parallel, one rerun, Ctrl-C, resume) and
//!   the output files ([`runner::execute`]).
//! - [`results`]: `summary.json` as read here, `results.csv`, the table of medians.
//! - [`plots`]: steps and seconds to solved against each swept hyperparameter (PNG).
//! - [`run`]: the whole command; returns the exit code.

pub mod plots;
pub mod results;
pub mod runner;
pub mod space;
pub mod spec;

pub use runner::exit_code;
pub use spec::SweepArgs;

/// Runs `sweep` with `args`; returns the process exit code ([`exit_code`]).
pub fn run(args: SweepArgs) -> i32 {
    let plan = match spec::resolve(&args) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("sweep: error: {e}");
            return exit_code::USAGE;
        }
    };
    match runner::execute(plan) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("sweep: error: {e:#}");
            exit_code::FAILED
        }
    }
}
