//! Collecting rollouts with a policy: what the actor processes and in-process training
//! share, and the view the learner reads rollouts through. Sits above `envs`, `policy` and
//! `protocol`; the roles (actor, learner) sit above it and never import each other.
//!
//! # Layout
//! - [`actions`]: the seam between an action distribution and an environment's action
//!   space: [`actions::distribution_for`] (which distribution a space takes),
//!   [`actions::action_shape`] (how its actions travel) and [`actions::ActionStepper`]
//!   (discrete indices, or continuous samples clipped to the box, handed to a `VecEnv`).
//! - [`collect`]: [`Collector`], E environments stepped with batched policy inference and
//!   host sampling, writing a rollout's sections in place; [`OwnedEpisode`], the tutorial's
//!   one-episode collection.
//! - [`owned`]: [`OwnedRollout`], a rollout in a host buffer with the wire layout.
//! - [`segment`]: [`Segment`], one rollout as the learner reads it (layout and sections,
//!   straight from shared memory or from an owned buffer).
//! - [`actor_seed`]: how actor i derives its seed from the run's seed.

pub mod actions;
pub mod collect;
pub mod owned;
pub mod segment;

pub use actions::{action_shape, distribution_for, ActionStepper};
pub use collect::{CollectError, Collector, OwnedEpisode};
pub use owned::OwnedRollout;
pub use segment::Segment;

/// Seed of actor `actor_id` in a run seeded with `run_seed` (SplitMix64 of both, so nearby
/// run seeds and actor ids give unrelated streams).
pub fn actor_seed(run_seed: u64, actor_id: u32) -> u64 {
    let mut z = run_seed ^ (actor_id as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actor_seeds_differ_and_repeat() {
        assert_eq!(actor_seed(1, 0), actor_seed(1, 0));
        assert_ne!(actor_seed(1, 0), actor_seed(1, 1));
        assert_ne!(actor_seed(1, 0), actor_seed(2, 0));
    }
}
