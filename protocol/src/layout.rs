//! [`RolloutLayout`]: where each section of a rollout lives in the flat f32 payload.
//!
//! One rollout is T steps of E environments. The table below is written once, in the
//! [`rollout_sections!`] invocation of this file, which defines the section views, their
//! ranges and the splitting of a payload from it.
//!
//! One rollout is T steps of E environments. The payload is one `[f32]` with these sections,
//! in this order, each row-major `[t][env]` (and `[t][env][obs]` for observations):
//!
//! | section | length | content |
//! |---|---|---|
//! | observations | (T + 1) · E · obs_dim | observation before step t; row T is the bootstrap observation after the last step |
//! | actions | T · E · action_dim | the action of step t: a discrete action's index as f32 (action_dim 1), or a continuous action's components as sampled (before any clipping to the action space) |
//! | behavior_log_probs | T · E | log π_behavior(a_t \| o_t): ≤ 0 for a discrete action; a Gaussian density's log, which can be positive |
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

/// Shape of one rollout: T steps × E environments, obs_dim values per observation and
/// action_dim per action. Built only by [`RolloutLayout::new`], so every length computed
/// from it fits comfortably in `usize`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RolloutLayout {
    num_steps: u32,
    num_envs: u32,
    obs_dim: u32,
    action_dim: u32,
}

/// How long a section is, in terms of the layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SectionSize {
    /// `(T + 1) · E · obs_dim`: one observation per step plus the bootstrap row.
    Observations,
    /// `T · E · action_dim`.
    Actions,
    /// `T · E`: one value per step.
    Steps,
    /// `T · E · obs_dim`: one observation per step.
    StepObservations,
    /// `T · E` capacity, of which a view shows the first `num_episodes`.
    Episodes,
}

/// Defines the sections once: the borrowed views [`RolloutSections`] and
/// [`RolloutSectionsMut`], [`SECTIONS`], a range method per section and the two ways of
/// splitting a payload, all in payload order.
macro_rules! rollout_sections {
    ($( $(#[doc = $doc:literal])+ $name:ident : $size:ident ),+ $(,)?) => {
        /// Borrowed read-only views of the sections of one rollout payload (lengths as in
        /// the [module table](self); the episode sections cut to `num_episodes`).
        #[derive(Debug, Clone, Copy, Default)]
        pub struct RolloutSections<'a> {
            $( $(#[doc = $doc])+ pub $name: &'a [f32], )+
        }

        /// Mutable views of the sections of one rollout payload, written in place in
        /// shared memory (same fields and lengths as [`RolloutSections`]).
        #[derive(Debug, Default)]
        pub struct RolloutSectionsMut<'a> {
            $( $(#[doc = $doc])+ pub $name: &'a mut [f32], )+
        }

        /// Every section's name and size, in payload order.
        pub const SECTIONS: &[(&str, SectionSize)] = &[$( (stringify!($name), SectionSize::$size) ),+];

        impl RolloutLayout {
            $(
                #[doc = concat!("Range of `", stringify!($name), "` in the payload (its whole capacity).")]
                pub fn $name(&self) -> Range<usize> {
                    self.range_of(stringify!($name))
                }
            )+

            /// Splits a payload into its sections, the episode sections cut to their first
            /// `num_episodes` entries; `None` unless `payload.len() == self.payload_len()`
            /// and `num_episodes <= T * E`.
            pub fn split<'a>(&self, payload: &'a [f32], num_episodes: u32) -> Option<RolloutSections<'a>> {
                if payload.len() != self.payload_len() || num_episodes > self.max_episodes() {
                    return None;
                }
                let rest = payload;
                $(
                    let (section, rest) = rest.split_at(self.section_len(SectionSize::$size));
                    let $name = self.view(SectionSize::$size, section, num_episodes);
                )+
                debug_assert!(rest.is_empty());
                Some(RolloutSections { $($name),+ })
            }

            /// Mutable counterpart of [`RolloutLayout::split`] (episode sections cut to
            /// `num_episodes`; pass [`RolloutLayout::max_episodes`] for their whole capacity).
            pub fn split_mut<'a>(&self, payload: &'a mut [f32], num_episodes: u32) -> Option<RolloutSectionsMut<'a>> {
                if payload.len() != self.payload_len() || num_episodes > self.max_episodes() {
                    return None;
                }
                let rest = payload;
                $(
                    let (section, rest) = rest.split_at_mut(self.section_len(SectionSize::$size));
                    let $name = match SectionSize::$size {
                        SectionSize::Episodes => &mut section[..num_episodes as usize],
                        _ => section,
                    };
                )+
                debug_assert!(rest.is_empty());
                Some(RolloutSectionsMut { $($name),+ })
            }
        }
    };
}

rollout_sections! {
    /// `[(T + 1) * E * obs_dim]`; row T is the bootstrap observation.
    observations: Observations,
    /// `[T * E * action_dim]` the actions (discrete: indices as f32).
    actions: Actions,
    /// `[T * E]` behavior log-probabilities (densities) of the actions.
    behavior_log_probs: Steps,
    /// `[T * E]` behavior value estimates.
    behavior_values: Steps,
    /// `[T * E]` rewards.
    rewards: Steps,
    /// `[T * E]` 0.0 / 1.0.
    terminated: Steps,
    /// `[T * E]` 0.0 / 1.0.
    truncated: Steps,
    /// `[T * E * obs_dim]` last observation of an episode that ended at that step, else zeros.
    final_observations: StepObservations,
    /// `[num_episodes]` returns of the episodes that finished (first part of a `[T * E]`
    /// capacity).
    episode_returns: Episodes,
    /// `[num_episodes]` lengths (steps) of the episodes that finished.
    episode_lengths: Episodes,
}

impl RolloutLayout {
    /// A layout of `num_steps` (T) × `num_envs` (E), `obs_dim` values per observation and
    /// `action_dim` per action. Each must be at least 1, T·E must fit `u32`, and the payload
    /// at the maximum episode count (T·E) at most [`MAX_ROLLOUT_FLOATS`].
    pub fn new(
        num_steps: u32,
        num_envs: u32,
        obs_dim: u32,
        action_dim: u32,
    ) -> Result<Self, ProtocolError> {
        let bad = |problem: String| ProtocolError::BadLayout {
            num_steps,
            num_envs,
            obs_dim,
            problem,
        };
        if num_steps == 0 || num_envs == 0 || obs_dim == 0 || action_dim == 0 {
            return Err(bad("every dimension must be at least 1".into()));
        }
        if num_steps.checked_mul(num_envs).is_none() {
            return Err(bad("T * E does not fit u32".into()));
        }
        // All in u128: cannot overflow for u32 inputs.
        let (t, e, d, a) = (
            num_steps as u128,
            num_envs as u128,
            obs_dim as u128,
            action_dim as u128,
        );
        let max = (t + 1) * e * d + t * e * a + 5 * t * e + t * e * d + 2 * t * e;
        if max > MAX_ROLLOUT_FLOATS as u128 {
            return Err(bad(format!(
                "{max} f32 at the maximum episode count exceed {MAX_ROLLOUT_FLOATS}"
            )));
        }
        Ok(Self {
            num_steps,
            num_envs,
            obs_dim,
            action_dim,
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

    /// Values per action: 1 for a discrete action, the dimension of a continuous one.
    pub fn action_dim(&self) -> u32 {
        self.action_dim
    }

    /// T · E: transitions per rollout, also the most episodes one rollout can finish.
    pub fn steps_envs(&self) -> usize {
        self.num_steps as usize * self.num_envs as usize
    }

    /// T · E as u32 (fits by construction): the largest valid `num_episodes`.
    pub fn max_episodes(&self) -> u32 {
        self.num_steps * self.num_envs
    }

    /// Length of a section of this size (its capacity, for the episode sections).
    pub fn section_len(&self, size: SectionSize) -> usize {
        let (te, d) = (self.steps_envs(), self.obs_dim as usize);
        match size {
            SectionSize::Observations => te * d + self.num_envs as usize * d,
            SectionSize::Actions => te * self.action_dim as usize,
            SectionSize::Steps | SectionSize::Episodes => te,
            SectionSize::StepObservations => te * d,
        }
    }

    fn view<'a>(&self, size: SectionSize, section: &'a [f32], num_episodes: u32) -> &'a [f32] {
        match size {
            SectionSize::Episodes => &section[..num_episodes as usize],
            _ => section,
        }
    }

    fn range_of(&self, name: &str) -> Range<usize> {
        let mut start = 0;
        for (section, size) in SECTIONS {
            let len = self.section_len(*size);
            if *section == name {
                return start..start + len;
            }
            start += len;
        }
        unreachable!("{name} is a section")
    }

    /// Length of everything before the two episode sections.
    pub fn fixed_len(&self) -> usize {
        self.episode_returns().start
    }

    /// Payload length of every rollout of this layout, in f32 elements:
    /// `(T+1)·E·obs_dim + T·E·action_dim + 5·T·E + T·E·obs_dim + 2·T·E`.
    pub fn payload_len(&self) -> usize {
        SECTIONS
            .iter()
            .map(|(_, size)| self.section_len(*size))
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_by_hand() {
        // T = 3, E = 2, obs_dim = 4.
        let l = RolloutLayout::new(3, 2, 4, 1).unwrap();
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
    fn continuous_actions_take_action_dim_values() {
        // T = 3, E = 2, obs_dim = 4, action_dim = 2: actions 12 values instead of 6.
        let l = RolloutLayout::new(3, 2, 4, 2).unwrap();
        assert_eq!(l.actions(), 32..44);
        assert_eq!(l.behavior_log_probs(), 44..50);
        assert_eq!(l.payload_len(), 110);
        let payload = vec![0f32; 110];
        let s = l.split(&payload, 1).unwrap();
        assert_eq!(s.actions.len(), 12);
        assert_eq!(s.episode_lengths.len(), 1);
    }

    #[test]
    fn the_reference_size() {
        // T = 64, E = 16, obs_dim = 4: 4160 + 6*1024 + 4096 = 14400 fixed, + 2 * 1024 episodes.
        let l = RolloutLayout::new(64, 16, 4, 1).unwrap();
        assert_eq!(l.fixed_len(), 14_400);
        assert_eq!(l.payload_len(), 16_448);
    }

    #[test]
    fn bad_layouts() {
        assert!(RolloutLayout::new(0, 1, 1, 1).is_err());
        assert!(RolloutLayout::new(1, 0, 1, 1).is_err());
        assert!(RolloutLayout::new(1, 1, 0, 1).is_err());
        assert!(RolloutLayout::new(1, 1, 1, 0).is_err());
        assert!(RolloutLayout::new(u32::MAX, 2, 1, 1).is_err());
        assert!(RolloutLayout::new(1 << 16, 1 << 16, 1, 1).is_err());
        assert!(RolloutLayout::new(1024, 1024, 1024, 1).is_err());
    }
}
