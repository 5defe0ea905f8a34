//! [`Segment`]: one rollout as the learner reads it.

use proxima_protocol::{RolloutLayout, RolloutSections};

/// One rollout: `T` steps of `E` environments, its sections as the wire layout has them
/// (every `[T * E]` slice row-major `[t][env]`; observations have the bootstrap row T).
/// Borrowed, so it can point straight into shared memory.
#[derive(Clone, Copy, Debug)]
pub struct Segment<'a> {
    pub layout: RolloutLayout,
    pub data: RolloutSections<'a>,
}

impl Segment<'_> {
    /// T.
    pub fn num_steps(&self) -> usize {
        self.layout.num_steps() as usize
    }

    /// E.
    pub fn num_envs(&self) -> usize {
        self.layout.num_envs() as usize
    }

    pub fn obs_dim(&self) -> usize {
        self.layout.obs_dim() as usize
    }

    /// Values per action.
    pub fn action_dim(&self) -> usize {
        self.layout.action_dim() as usize
    }

    /// T · E transitions.
    pub fn len(&self) -> usize {
        self.layout.steps_envs()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}
