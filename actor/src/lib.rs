//! The actor: steps E environments with its copy of the policy and publishes rollouts to the
//! learner; picks up the newest weights between rollouts. The collection itself (the
//! collector, seeds, owned buffers) lives in `proxima_rollout`, shared with in-process
//! training.
//!
//! # Layout
//! - [`run`]: the actor process as named steps: open the run's ports, wait for the learner's
//!   run spec, follow it (check it, build the network and the collector), then collect and
//!   publish until told to stop; [`run::check_spec`] refuses a spec this actor cannot follow.
//! - [`cli`]: the actor's command line (the `actor` binary is `cli::main`).

pub mod cli;
pub mod run;
