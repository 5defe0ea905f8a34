//! [`RolloutLayout`]: where each section of a rollout lives in the flat f32 payload.
//!
//! One rollout is T steps of E environments. The payload is one `[f32]` with these sections,
//! in this order, each row-major `[t][env]` (and `[t][env][obs]` for observations):
//!
//! | section | length | content |
//! |---|---|---|
//! | observations | (T + 1) · E · obs_dim | observation before step t; row T is the bootstrap observation after the last step |
//! | actions | T · E | discrete action index, as f32 |
//! | behavior_log_probs | T · E | log π_behavior(a_t \| o_t), ≤ 0 |
//! | behavior_values | T · E | V_behavior(o_t) |
//! | rewards | T · E | reward of step t |
//! | terminated | T · E | 1.0 if the episode ended in a terminal state at step t, else 0.0 |
//! | truncated | T · E | 1.0 if the episode was cut off (time limit) at step t, else 0.0 |
//! | final_observations | T · E · obs_dim | the last observation of an episode that ended at step t (needed to bootstrap truncated episodes: observations\[t+1\] is already the reset observation); zeros where no episode ended |
//! | episode_returns | T · E (capacity) | the first `num_episodes` entries: undiscounted return of each episode that finished in this rollout; the rest unused (0.0) |
//! | episode_lengths | T · E (capacity) | the first `num_episodes` entries: its length in steps (integer-valued f32); the rest unused (0.0) |
//!
//! The payload length is therefore the same for every rollout of a layout,
//! [`RolloutLayout::payload_len`]: an actor loans it before it knows how many episodes will
//! finish, writes every section in place while stepping, and sets `num_episodes` at the end
//! (T · E is also the most episodes T steps of E envs can finish). The section views
//! ([`RolloutSections`], [`RolloutSectionsMut`]) show only the first `num_episodes` entries.

use std::ops::Range;

use crate::error::ProtocolError;

/// Largest rollout payload, in f32 elements (2^28 = 1 GiB), at the maximum episode count.
pub const MAX_ROLLOUT_FLOATS: usize = 1 << 28;

/// Shape of one rollout: T steps × E environments × obs_dim. Built only by
/// [`RolloutLayout::new`], so every length computed from it fits comfortably in `usize`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RolloutLayout {
    num_steps: u32,
    num_envs: u32,
    obs_dim: u32,
}

/// Borrowed read-only views of the sections of one rollout payload (lengths as in the
/// [module table](self)).
#[derive(Debug, Clone, Copy)]
pub struct RolloutSections<'a> {
    /// `[(T + 1) * E * obs_dim]`; row T is the bootstrap observation.
    pub observations: &'a [f32],
    /// `[T * E]` action indices.
    pub actions: &'a [f32],
    /// `[T * E]` behavior log-probabilities of the actions.
    pub behavior_log_probs: &'a [f32],
    /// `[T * E]` behavior value estimates.
    pub behavior_values: &'a [f32],
    /// `[T * E]` rewards.
    pub rewards: &'a [f32],
    /// `[T * E]` 0.0 / 1.0.
    pub terminated: &'a [f32],
    /// `[T * E]` 0.0 / 1.0.
    pub truncated: &'a [f32],
    /// `[T * E * obs_dim]` last observation of an episode that ended at that step, else zeros.
    pub final_observations: &'a [f32],
    /// `[num_episodes]` returns of the episodes that finished (first part of a `[T * E]`
    /// capacity).
    pub episode_returns: &'a [f32],
    /// `[num_episodes]` lengths (steps) of the episodes that finished.
    pub episode_lengths: &'a [f32],
}

/// Mutable views of the sections of one rollout payload, written in place in shared memory
/// (same fields and lengths as [`RolloutSections`]).
#[derive(Debug)]
pub struct RolloutSectionsMut<'a> {
    /// `[(T + 1) * E * obs_dim]`; row T is the bootstrap observation.
    pub observations: &'a mut [f32],
    /// `[T * E]` action indices.
    pub actions: &'a mut [f32],
    /// `[T * E]` behavior log-probabilities of the actions.
    pub behavior_log_probs: &'a mut [f32],
    /// `[T * E]` behavior value estimates.
    pub behavior_values: &'a mut [f32],
    /// `[T * E]` rewards.
    pub rewards: &'a mut [f32],
    /// `[T * E]` 0.0 / 1.0.
    pub terminated: &'a mut [f32],
    /// `[T * E]` 0.0 / 1.0.
    pub truncated: &'a mut [f32],
    /// `[T * E * obs_dim]` last observation of an episode that ended at that step, else zeros.
    pub final_observations: &'a mut [f32],
    /// `[num_episodes]` returns of the episodes that finished (first part of a `[T * E]`
    /// capacity).
    pub episode_returns: &'a mut [f32],
    /// `[num_episodes]` lengths (steps) of the episodes that finished.
    pub episode_lengths: &'a mut [f32],
}

impl RolloutLayout {
    /// A layout of `num_steps` (T) × `num_envs` (E) × `obs_dim`. Each must be at least 1, T·E
    /// must fit `u32`, and the payload at the maximum episode count (T·E) at most
    /// [`MAX_ROLLOUT_FLOATS`].
    pub fn new(num_steps: u32, num_envs: u32, obs_dim: u32) -> Result<Self, ProtocolError> {
        let bad = |problem: String| ProtocolError::BadLayout {
            num_steps,
            num_envs,
            obs_dim,
            problem,
        };
        if num_steps == 0 || num_envs == 0 || obs_dim == 0 {
            return Err(bad("every dimension must be at least 1".into()));
        }
        if num_steps.checked_mul(num_envs).is_none() {
            return Err(bad("T * E does not fit u32".into()));
        }
        // All in u128: cannot overflow for u32 inputs.
        let (t, e, d) = (num_steps as u128, num_envs as u128, obs_dim as u128);
        let max = (t + 1) * e * d + 6 * t * e + t * e * d + 2 * t * e;
        if max > MAX_ROLLOUT_FLOATS as u128 {
            return Err(bad(format!(
                "{max} f32 at the maximum episode count exceed {MAX_ROLLOUT_FLOATS}"
            )));
        }
        Ok(Self {
            num_steps,
            num_envs,
            obs_dim,
        })
    }

    /// T: steps per rollout.
    pub fn num_steps(&self) -> u32 {
        self.num_steps
    }

    /// E: environments per actor.
    pub fn num_envs(&self) -> u32 {
        self.num_envs
    }

    /// Length of one observation vector.
    pub fn obs_dim(&self) -> u32 {
        self.obs_dim
    }

    /// T · E: transitions per rollout, also the most episodes one rollout can finish.
    pub fn steps_envs(&self) -> usize {
        self.num_steps as usize * self.num_envs as usize
    }

    /// T · E as u32 (fits by construction): the largest valid `num_episodes`.
    pub fn max_episodes(&self) -> u32 {
        self.num_steps * self.num_envs
    }

    fn te(&self) -> usize {
        self.steps_envs()
    }

    fn obs_len(&self) -> usize {
        (self.num_steps as usize + 1) * self.num_envs as usize * self.obs_dim as usize
    }

    fn final_obs_len(&self) -> usize {
        self.te() * self.obs_dim as usize
    }

    /// Range of the i-th `[T * E]` section after observations (0 = actions … 5 = truncated).
    fn te_section(&self, i: usize) -> Range<usize> {
        let start = self.obs_len() + i * self.te();
        start..start + self.te()
    }

    /// Length of everything before the two episode sections.
    pub fn fixed_len(&self) -> usize {
        self.obs_len() + 6 * self.te() + self.final_obs_len()
    }

    /// Payload length of every rollout of this layout, in f32 elements:
    /// `(T+1)·E·obs_dim + 6·T·E + T·E·obs_dim + 2·T·E`.
    pub fn payload_len(&self) -> usize {
        self.fixed_len() + 2 * self.te()
    }

    /// `observations`: `[(T + 1) * E * obs_dim]`, starting at 0.
    pub fn observations(&self) -> Range<usize> {
        0..self.obs_len()
    }

    /// `actions`: `[T * E]`.
    pub fn actions(&self) -> Range<usize> {
        self.te_section(0)
    }

    /// `behavior_log_probs`: `[T * E]`.
    pub fn behavior_log_probs(&self) -> Range<usize> {
        self.te_section(1)
    }

    /// `behavior_values`: `[T * E]`.
    pub fn behavior_values(&self) -> Range<usize> {
        self.te_section(2)
    }

    /// `rewards`: `[T * E]`.
    pub fn rewards(&self) -> Range<usize> {
        self.te_section(3)
    }

    /// `terminated`: `[T * E]`.
    pub fn terminated(&self) -> Range<usize> {
        self.te_section(4)
    }

    /// `truncated`: `[T * E]`.
    pub fn truncated(&self) -> Range<usize> {
        self.te_section(5)
    }

    /// `final_observations`: `[T * E * obs_dim]`.
    pub fn final_observations(&self) -> Range<usize> {
        let start = self.te_section(5).end;
        start..start + self.final_obs_len()
    }

    /// `episode_returns`: `[T * E]` capacity, the first `num_episodes` used.
    pub fn episode_returns(&self) -> Range<usize> {
        let start = self.fixed_len();
        start..start + self.te()
    }

    /// `episode_lengths`: `[T * E]` capacity, the first `num_episodes` used; the last section.
    pub fn episode_lengths(&self) -> Range<usize> {
        let start = self.fixed_len() + self.te();
        start..start + self.te()
    }

    /// Splits a payload into its sections, the episode sections cut to their first
    /// `num_episodes` entries; `None` unless `payload.len() == self.payload_len()` and
    /// `num_episodes <= T * E`.
    pub fn split<'a>(&self, payload: &'a [f32], num_episodes: u32) -> Option<RolloutSections<'a>> {
        if payload.len() != self.payload_len() || num_episodes > self.max_episodes() {
            return None;
        }
        let n = num_episodes as usize;
        let (observations, rest) = payload.split_at(self.obs_len());
        let (actions, rest) = rest.split_at(self.te());
        let (behavior_log_probs, rest) = rest.split_at(self.te());
        let (behavior_values, rest) = rest.split_at(self.te());
        let (rewards, rest) = rest.split_at(self.te());
        let (terminated, rest) = rest.split_at(self.te());
        let (truncated, rest) = rest.split_at(self.te());
        let (final_observations, rest) = rest.split_at(self.final_obs_len());
        let (episode_returns, episode_lengths) = rest.split_at(self.te());
        Some(RolloutSections {
            observations,
            actions,
            behavior_log_probs,
            behavior_values,
            rewards,
            terminated,
            truncated,
            final_observations,
            episode_returns: &episode_returns[..n],
            episode_lengths: &episode_lengths[..n],
        })
    }

    /// Mutable counterpart of [`RolloutLayout::split`] (episode sections cut to
    /// `num_episodes`; pass [`RolloutLayout::max_episodes`] for their whole capacity).
    pub fn split_mut<'a>(
        &self,
        payload: &'a mut [f32],
        num_episodes: u32,
    ) -> Option<RolloutSectionsMut<'a>> {
        if payload.len() != self.payload_len() || num_episodes > self.max_episodes() {
            return None;
        }
        let n = num_episodes as usize;
        let (observations, rest) = payload.split_at_mut(self.obs_len());
        let (actions, rest) = rest.split_at_mut(self.te());
        let (behavior_log_probs, rest) = rest.split_at_mut(self.te());
        let (behavior_values, rest) = rest.split_at_mut(self.te());
        let (rewards, rest) = rest.split_at_mut(self.te());
        let (terminated, rest) = rest.split_at_mut(self.te());
        let (truncated, rest) = rest.split_at_mut(self.te());
        let (final_observations, rest) = rest.split_at_mut(self.final_obs_len());
        let (episode_returns, episode_lengths) = rest.split_at_mut(self.te());
        Some(RolloutSectionsMut {
            observations,
            actions,
            behavior_log_probs,
            behavior_values,
            rewards,
            terminated,
            truncated,
            final_observations,
            episode_returns: &mut episode_returns[..n],
            episode_lengths: &mut episode_lengths[..n],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_by_hand() {
        // T = 3, E = 2, obs_dim = 4.
        let l = RolloutLayout::new(3, 2, 4).unwrap();
        assert_eq!(l.steps_envs(), 6);
        assert_eq!(l.max_episodes(), 6);
        assert_eq!(l.observations(), 0..32); // (3+1)*2*4
        assert_eq!(l.actions(), 32..38);
        assert_eq!(l.behavior_log_probs(), 38..44);
        assert_eq!(l.behavior_values(), 44..50);
        assert_eq!(l.rewards(), 50..56);
        assert_eq!(l.terminated(), 56..62);
        assert_eq!(l.truncated(), 62..68);
        assert_eq!(l.final_observations(), 68..92); // 3*2*4
        assert_eq!(l.fixed_len(), 92);
        assert_eq!(l.episode_returns(), 92..98);
        assert_eq!(l.episode_lengths(), 98..104);
        assert_eq!(l.payload_len(), 104);

        let payload: Vec<f32> = (0..104).map(|i| i as f32).collect();
        let s = l.split(&payload, 2).unwrap();
        assert_eq!(s.observations.len(), 32);
        assert_eq!(s.actions[0], 32.0);
        assert_eq!(s.truncated[5], 67.0);
        assert_eq!(s.final_observations[0], 68.0);
        assert_eq!(s.episode_returns, &[92.0, 93.0]);
        assert_eq!(s.episode_lengths, &[98.0, 99.0]);
        assert_eq!(l.split(&payload, 0).unwrap().episode_returns.len(), 0);
        assert_eq!(l.split(&payload, 6).unwrap().episode_lengths.len(), 6);
        assert!(l.split(&payload, 7).is_none());
        assert!(l.split(&payload[..103], 2).is_none());

        let mut payload = payload;
        let m = l.split_mut(&mut payload, 2).unwrap();
        m.rewards[1] = -1.0;
        m.episode_lengths[1] = 7.0;
        assert_eq!(payload[51], -1.0);
        assert_eq!(payload[99], 7.0);
    }

    #[test]
    fn the_reference_size() {
        // T = 64, E = 16, obs_dim = 4: 4160 + 6*1024 + 4096 = 14400 fixed, + 2 * 1024 episodes.
        let l = RolloutLayout::new(64, 16, 4).unwrap();
        assert_eq!(l.fixed_len(), 14_400);
        assert_eq!(l.payload_len(), 16_448);
    }

    #[test]
    fn bad_layouts() {
        assert!(RolloutLayout::new(0, 1, 1).is_err());
        assert!(RolloutLayout::new(1, 0, 1).is_err());
        assert!(RolloutLayout::new(1, 1, 0).is_err());
        assert!(RolloutLayout::new(u32::MAX, 2, 1).is_err());
        assert!(RolloutLayout::new(1 << 16, 1 << 16, 1).is_err());
        assert!(RolloutLayout::new(1024, 1024, 1024).is_err());
    }
}
