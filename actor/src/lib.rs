//! The actor: steps E environments with its copy of the policy and publishes rollouts to the
//! learner; picks up the newest weights between rollouts.
//!
//! # Layout
//! - [`collect`]: [`collect::Collector`], E environments stepped with batched policy
//!   inference, writing a rollout's sections in place.
//! - [`OwnedRollout`]: a rollout in a host buffer with the wire layout (in-process training
//!   and tests).
//! - [`run`]: the actor process: follow the run spec, hold the newest weights, publish
//!   rollouts; [`run::check_spec`] refuses a spec this actor cannot follow.
//! - [`actor_seed`]: how actor i derives its seed from the run's seed.

pub mod collect;
pub mod run;

use proxima_protocol::{ProtocolError, RolloutLayout, RolloutSections, RolloutSectionsMut};

/// Seed of actor `actor_id` in a run seeded with `run_seed` (SplitMix64 of both, so nearby
/// run seeds and actor ids give unrelated streams).
pub fn actor_seed(run_seed: u64, actor_id: u32) -> u64 {
    let mut z = run_seed ^ (actor_id as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A rollout held in a host vector with exactly the wire layout (without the episode
/// statistics, which the collector reports separately).
pub struct OwnedRollout {
    layout: RolloutLayout,
    payload: Vec<f32>,
}

impl OwnedRollout {
    pub fn new(num_steps: u32, num_envs: u32, obs_dim: u32) -> Result<Self, ProtocolError> {
        let layout = RolloutLayout::new(num_steps, num_envs, obs_dim)?;
        Ok(Self {
            layout,
            payload: vec![0.0; layout.payload_len()],
        })
    }

    pub fn layout(&self) -> &RolloutLayout {
        &self.layout
    }

    pub fn sections(&self) -> RolloutSections<'_> {
        self.layout
            .split(&self.payload, 0)
            .expect("payload sized by its layout")
    }

    pub fn sections_mut(&mut self) -> RolloutSectionsMut<'_> {
        self.layout
            .split_mut(&mut self.payload, 0)
            .expect("payload sized by its layout")
    }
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
