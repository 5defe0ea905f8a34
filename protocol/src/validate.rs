//! Validation of received rollouts: pure functions, no iceoryx2.
//!
//! [`validate_rollout`] checks a header and payload against what the learner expects
//! ([`ValidationContext`]) and returns the first problem as a [`Rejection`]. It never panics,
//! whatever the input (fuzzed in the tests). Rollouts acted by a too-old policy version are not
//! rejected here: the learner drops those with its `max_policy_lag` and counts them apart.

use std::fmt;

use crate::layout::{RolloutLayout, RolloutSections};
use crate::spec::ActionShape;
use crate::wire::RolloutHeader;
use crate::PROTOCOL_VERSION;

/// Largest log-probability accepted: log π ≤ 0 mathematically; this tolerance absorbs f32
/// rounding of a log-softmax near probability 1.
pub const LOG_PROB_TOLERANCE: f32 = 1e-5;

/// Longest episode length accepted (2^24: f32 represents every integer up to it).
pub const MAX_EPISODE_LENGTH: f32 = 16_777_216.0;

/// The ranges a rollout's values must lie in: what the environment declares (its
/// observation space, its rewards, its time limit). Finite values outside them cannot come
/// from the environment, and one of them (a reward of 1e38) is enough to derail an update.
#[derive(Debug, Clone, PartialEq)]
pub struct ValueBounds {
    /// `[obs_dim]` lowest value of each observation component (`-inf` where unbounded).
    pub obs_low: Vec<f32>,
    /// `[obs_dim]` highest value of each observation component (`+inf` where unbounded).
    pub obs_high: Vec<f32>,
    /// Lowest reward of one step.
    pub reward_low: f32,
    /// Highest reward of one step.
    pub reward_high: f32,
    /// The environment's time limit: no episode is longer.
    pub max_episode_steps: u32,
}

impl ValueBounds {
    /// No bound on observations and rewards; episodes up to [`MAX_EPISODE_LENGTH`] steps.
    pub fn unbounded(obs_dim: usize) -> Self {
        Self {
            obs_low: vec![f32::NEG_INFINITY; obs_dim],
            obs_high: vec![f32::INFINITY; obs_dim],
            reward_low: f32::NEG_INFINITY,
            reward_high: f32::INFINITY,
            max_episode_steps: MAX_EPISODE_LENGTH as u32,
        }
    }

    /// Largest magnitude an episode's return can have: every step at the larger reward
    /// bound (infinite when rewards are unbounded).
    pub fn max_abs_return(&self) -> f32 {
        self.max_episode_steps as f32 * self.reward_low.abs().max(self.reward_high.abs())
    }

    fn obs_bounded(&self) -> bool {
        self.obs_low
            .iter()
            .chain(&self.obs_high)
            .any(|b| b.is_finite())
    }

    /// Whether every row of `obs` (`[rows * obs_dim]`) lies within the bounds.
    fn obs_within(&self, obs: &[f32]) -> bool {
        let d = self.obs_low.len();
        if d == 0 || !self.obs_bounded() {
            return true;
        }
        obs.chunks_exact(d).all(|row| {
            !row.iter()
                .zip(self.obs_low.iter().zip(&self.obs_high))
                .fold(false, |acc, (v, (lo, hi))| acc | (*v < *lo) | (*v > *hi))
        })
    }
}

/// What the learner expects of every rollout.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidationContext {
    /// The run's layout (from the [`RunSpec`](crate::RunSpec)).
    pub layout: RolloutLayout,
    /// The actions' kind and size: discrete actions must be integers in `0..num_actions`,
    /// continuous ones finite (any value: the sample is sent before clipping).
    pub action: ActionShape,
    /// Actor ids must be `< num_actors`.
    pub num_actors: u32,
    /// The learner's newest policy version; a rollout claiming a later one is rejected.
    pub current_policy_version: u64,
    /// The learner's incarnation; rollouts for another learner are rejected.
    pub learner_start_unix_ms: u64,
    /// Ranges of observations, rewards and episode lengths.
    pub bounds: ValueBounds,
}

/// Why a rollout was rejected: one variant per reason, checked in declaration order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Rejection {
    /// `protocol_version` differs from [`PROTOCOL_VERSION`].
    WrongProtocolVersion,
    /// `learner_start_unix_ms` is not the current learner's (stale actor of an earlier learner).
    WrongLearnerIncarnation,
    /// `actor_id >= num_actors`.
    UnknownActor,
    /// (`num_steps`, `num_envs`, `obs_dim`) differ from the run's layout.
    WrongShape,
    /// `num_episodes > T * E`.
    NumEpisodesTooLarge,
    /// The payload length is not `layout.payload_len()`.
    WrongLength,
    /// `policy_version` is newer than the learner's current version.
    FuturePolicyVersion,
    /// A NaN or infinity anywhere in the payload.
    NonFinite,
    /// An action is not an integer.
    NonIntegerAction,
    /// An action is outside `0..num_actions`.
    ActionOutOfRange,
    /// A terminated or truncated flag is neither 0.0 nor 1.0.
    BadFlag,
    /// A discrete action's behavior log-probability is above [`LOG_PROB_TOLERANCE`].
    PositiveLogProb,
    /// A final observation is non-zero at a step where no episode ended.
    FinalObservationWithoutEnd,
    /// `num_episodes` differs from the number of steps flagged terminated or truncated.
    EpisodeCountMismatch,
    /// An episode length is not an integer in `1..=max_episode_steps`.
    BadEpisodeLength,
    /// An observation (or final observation) lies outside the observation space.
    ObservationOutOfRange,
    /// A reward lies outside the environment's reward range.
    RewardOutOfRange,
    /// An episode return is larger in magnitude than the time limit times the largest reward.
    EpisodeReturnOutOfRange,
    /// The behavior log-probabilities disagree with what the policy version that acted gives
    /// for the same observations and actions (checked by the learner, which keeps that
    /// version; see `proxima_learner`'s behavior check).
    BehaviorMismatch,
}

impl Rejection {
    /// Every variant, in declaration order (index = position in [`RejectionCounts`]).
    pub const ALL: [Rejection; 19] = [
        Rejection::WrongProtocolVersion,
        Rejection::WrongLearnerIncarnation,
        Rejection::UnknownActor,
        Rejection::WrongShape,
        Rejection::NumEpisodesTooLarge,
        Rejection::WrongLength,
        Rejection::FuturePolicyVersion,
        Rejection::NonFinite,
        Rejection::NonIntegerAction,
        Rejection::ActionOutOfRange,
        Rejection::BadFlag,
        Rejection::PositiveLogProb,
        Rejection::FinalObservationWithoutEnd,
        Rejection::EpisodeCountMismatch,
        Rejection::BadEpisodeLength,
        Rejection::ObservationOutOfRange,
        Rejection::RewardOutOfRange,
        Rejection::EpisodeReturnOutOfRange,
        Rejection::BehaviorMismatch,
    ];

    /// Stable snake_case name, for logs and metrics.
    pub fn as_str(&self) -> &'static str {
        match self {
            Rejection::WrongProtocolVersion => "wrong_protocol_version",
            Rejection::WrongLearnerIncarnation => "wrong_learner_incarnation",
            Rejection::UnknownActor => "unknown_actor",
            Rejection::WrongShape => "wrong_shape",
            Rejection::NumEpisodesTooLarge => "num_episodes_too_large",
            Rejection::WrongLength => "wrong_length",
            Rejection::FuturePolicyVersion => "future_policy_version",
            Rejection::NonFinite => "non_finite",
            Rejection::NonIntegerAction => "non_integer_action",
            Rejection::ActionOutOfRange => "action_out_of_range",
            Rejection::BadFlag => "bad_flag",
            Rejection::PositiveLogProb => "positive_log_prob",
            Rejection::FinalObservationWithoutEnd => "final_observation_without_end",
            Rejection::EpisodeCountMismatch => "episode_count_mismatch",
            Rejection::BadEpisodeLength => "bad_episode_length",
            Rejection::ObservationOutOfRange => "observation_out_of_range",
            Rejection::RewardOutOfRange => "reward_out_of_range",
            Rejection::EpisodeReturnOutOfRange => "episode_return_out_of_range",
            Rejection::BehaviorMismatch => "behavior_mismatch",
        }
    }

    fn index(&self) -> usize {
        *self as usize
    }
}

impl fmt::Display for Rejection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Counts of rejected rollouts per reason.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RejectionCounts {
    counts: [u64; Rejection::ALL.len()],
    total: u64,
}

impl RejectionCounts {
    /// All zero.
    pub fn new() -> Self {
        Self::default()
    }

    /// Counts one rejection.
    pub fn record(&mut self, r: Rejection) {
        self.counts[r.index()] += 1;
        self.total += 1;
    }

    /// Rejections for one reason.
    pub fn get(&self, r: Rejection) -> u64 {
        self.counts[r.index()]
    }

    /// All rejections.
    pub fn total(&self) -> u64 {
        self.total
    }

    /// `(reason, count)` for every reason with a non-zero count, in declaration order.
    pub fn iter(&self) -> impl Iterator<Item = (Rejection, u64)> + '_ {
        Rejection::ALL
            .iter()
            .map(|r| (*r, self.get(*r)))
            .filter(|(_, n)| *n > 0)
    }
}

/// Saved (in checkpoints, summaries) as a map from reason name to count, reasons with a
/// zero count left out: `{"non_finite": 2, "unknown_actor": 1}`.
impl serde::Serialize for RejectionCounts {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = s.serialize_map(None)?;
        for (r, n) in self.iter() {
            map.serialize_entry(r.as_str(), &n)?;
        }
        map.end()
    }
}

impl<'de> serde::Deserialize<'de> for RejectionCounts {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let map = std::collections::BTreeMap::<String, u64>::deserialize(d)?;
        let mut counts = RejectionCounts::new();
        for (name, n) in map {
            let r = Rejection::ALL
                .iter()
                .find(|r| r.as_str() == name)
                .ok_or_else(|| {
                    serde::de::Error::custom(format!("unknown rejection reason {name:?}"))
                })?;
            counts.counts[r.index()] += n;
            counts.total += n;
        }
        Ok(counts)
    }
}

impl fmt::Display for RejectionCounts {
    /// `total=3 (non_finite=2, unknown_actor=1)`, or `total=0`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "total={}", self.total)?;
        let mut first = true;
        for (r, n) in self.iter() {
            f.write_str(if first { " (" } else { ", " })?;
            write!(f, "{}={n}", r.as_str())?;
            first = false;
        }
        if !first {
            f.write_str(")")?;
        }
        Ok(())
    }
}

/// Checks a received rollout; `Ok(())` means every section may be used as is.
///
/// Checks, in this order: protocol version, learner incarnation, actor id, shape, episode
/// count bound, payload length, policy version not in the future, all values finite, actions
/// integer and in range, flags 0/1, log-probs ≤ [`LOG_PROB_TOLERANCE`], final observations
/// zero where no episode ended, `num_episodes` equal to the number of ended steps, episode
/// lengths integer in `1..=max_episode_steps`, then the value ranges of [`ValueBounds`]:
/// observations (and final observations) within the observation space, rewards within the
/// reward range, episode returns within the time limit times the largest reward.
pub fn validate_rollout(
    header: &RolloutHeader,
    payload: &[f32],
    ctx: &ValidationContext,
) -> Result<(), Rejection> {
    let layout = &ctx.layout;
    if header.protocol_version != PROTOCOL_VERSION {
        return Err(Rejection::WrongProtocolVersion);
    }
    if header.learner_start_unix_ms != ctx.learner_start_unix_ms {
        return Err(Rejection::WrongLearnerIncarnation);
    }
    if header.actor_id >= ctx.num_actors {
        return Err(Rejection::UnknownActor);
    }
    if (
        header.num_steps,
        header.num_envs,
        header.obs_dim,
        header.action_dim,
    ) != (
        layout.num_steps(),
        layout.num_envs(),
        layout.obs_dim(),
        layout.action_dim(),
    ) {
        return Err(Rejection::WrongShape);
    }
    if header.num_episodes > layout.max_episodes() {
        return Err(Rejection::NumEpisodesTooLarge);
    }
    // Some(..) unless the length is wrong (num_episodes was bounded just above).
    let Some(s) = layout.split(payload, header.num_episodes) else {
        return Err(Rejection::WrongLength);
    };
    if header.policy_version > ctx.current_policy_version {
        return Err(Rejection::FuturePolicyVersion);
    }
    let obs_dim = layout.obs_dim() as usize;
    // The common case, a valid rollout, in one vectorized pass; any doubt goes to the
    // check-by-check pass, which names the first failed check.
    let ended = match values_valid(&s, payload, ctx.action, obs_dim) {
        Some(ended) => ended,
        None => first_bad_value(&s, payload, ctx.action, obs_dim)?,
    };
    if ended != u64::from(header.num_episodes) {
        return Err(Rejection::EpisodeCountMismatch);
    }
    let max_len = (ctx.bounds.max_episode_steps as f32).min(MAX_EPISODE_LENGTH);
    if s.episode_lengths
        .iter()
        .any(|n| n.fract() != 0.0 || *n < 1.0 || *n > max_len)
    {
        return Err(Rejection::BadEpisodeLength);
    }
    let b = &ctx.bounds;
    if !b.obs_within(s.observations) || !obs_within_where_ended(b, &s) {
        return Err(Rejection::ObservationOutOfRange);
    }
    if !none_is(s.rewards, |r| r < b.reward_low || r > b.reward_high) {
        return Err(Rejection::RewardOutOfRange);
    }
    let max_return = b.max_abs_return();
    if s.episode_returns.iter().any(|r| r.abs() > max_return) {
        return Err(Rejection::EpisodeReturnOutOfRange);
    }
    Ok(())
}

/// Final observations are zero where no episode ended (checked before); where one did,
/// they are observations and must lie within the bounds.
fn obs_within_where_ended(b: &ValueBounds, s: &RolloutSections<'_>) -> bool {
    let d = b.obs_low.len();
    if d == 0 || !b.obs_bounded() {
        return true;
    }
    s.final_observations
        .chunks_exact(d)
        .zip(s.terminated.iter().zip(s.truncated))
        .all(|(row, (te, tr))| (*te == 0.0 && *tr == 0.0) || b.obs_within(row))
}

/// Whether no element of `xs` is `bad`: an OR over blocks of 64 without branches (which
/// the compiler vectorizes), stopping at the first block with a hit.
fn none_is(xs: &[f32], bad: impl Fn(f32) -> bool) -> bool {
    xs.chunks(64)
        .all(|block| !block.iter().fold(false, |acc, &v| acc | bad(v)))
}

/// The value checks of [`validate_rollout`] (finite, actions, flags, log-probs, final
/// observations) in one pass written for speed: `Some(number of ended steps)` when all pass,
/// `None` when any fails (then [`first_bad_value`] says which). A 32 KiB rollout took about
/// 10 µs check by check and short-circuiting, most of a rollout's delivery time.
fn values_valid(
    s: &RolloutSections<'_>,
    payload: &[f32],
    action: ActionShape,
    obs_dim: usize,
) -> Option<u64> {
    let not_flag = |v: f32| !(v == 0.0 || v == 1.0);
    let actions_ok = match action {
        // Finite by now, so the integer cast is exact for integers in range; and a
        // probability's log is at most 0.
        ActionShape::Discrete { num_actions } => {
            let n = num_actions as f32;
            none_is(s.actions, |a| {
                !(a >= 0.0 && a < n && (a as i32) as f32 == a)
            }) && none_is(s.behavior_log_probs, |lp| lp > LOG_PROB_TOLERANCE)
        }
        // Any finite sample; a density's log may be positive.
        ActionShape::Continuous { .. } => true,
    };
    let ok = none_is(payload, |v| !v.is_finite())
        && actions_ok
        && none_is(s.terminated, not_flag)
        && none_is(s.truncated, not_flag);
    if !ok {
        return None;
    }
    let mut ended = 0u64;
    let mut stray = false;
    for ((term, trunc), final_obs) in s
        .terminated
        .iter()
        .zip(s.truncated)
        .zip(s.final_observations.chunks_exact(obs_dim))
    {
        let end = *term == 1.0 || *trunc == 1.0;
        ended += end as u64;
        stray |= !end & final_obs.iter().fold(false, |acc, v| acc | (*v != 0.0));
    }
    (!stray).then_some(ended)
}

/// The value checks of [`validate_rollout`] one by one, in its documented order: the first
/// that fails, or the number of ended steps.
fn first_bad_value(
    s: &RolloutSections<'_>,
    payload: &[f32],
    action: ActionShape,
    obs_dim: usize,
) -> Result<u64, Rejection> {
    if !payload.iter().all(|v| v.is_finite()) {
        return Err(Rejection::NonFinite);
    }
    let discrete = match action {
        ActionShape::Discrete { num_actions } => Some(num_actions as f32),
        ActionShape::Continuous { .. } => None,
    };
    if let Some(num_actions) = discrete {
        if s.actions.iter().any(|a| a.fract() != 0.0) {
            return Err(Rejection::NonIntegerAction);
        }
        if s.actions.iter().any(|a| *a < 0.0 || *a >= num_actions) {
            return Err(Rejection::ActionOutOfRange);
        }
    }
    let is_flag = |v: &f32| *v == 0.0 || *v == 1.0;
    if !s.terminated.iter().all(is_flag) || !s.truncated.iter().all(is_flag) {
        return Err(Rejection::BadFlag);
    }
    // A Gaussian log-density may be positive: only a probability's log is bounded by 0.
    if discrete.is_some()
        && s.behavior_log_probs
            .iter()
            .any(|lp| *lp > LOG_PROB_TOLERANCE)
    {
        return Err(Rejection::PositiveLogProb);
    }
    let mut ended: u64 = 0;
    for ((term, trunc), final_obs) in s
        .terminated
        .iter()
        .zip(s.truncated)
        .zip(s.final_observations.chunks_exact(obs_dim))
    {
        if *term == 1.0 || *trunc == 1.0 {
            ended += 1;
        } else if final_obs.iter().any(|v| *v != 0.0) {
            return Err(Rejection::FinalObservationWithoutEnd);
        }
    }
    Ok(ended)
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: u32 = 4;
    const E: u32 = 3;
    const D: u32 = 2;

    fn ctx() -> ValidationContext {
        ValidationContext {
            layout: RolloutLayout::new(T, E, D, 1).unwrap(),
            action: crate::ActionShape::Discrete { num_actions: 2 },
            num_actors: 2,
            current_policy_version: 10,
            learner_start_unix_ms: 777,
            bounds: ValueBounds::unbounded(D as usize),
        }
    }

    /// A valid rollout with one finished episode (env 1 terminated at step 2).
    fn good() -> (RolloutHeader, Vec<f32>) {
        let c = ctx();
        let header = RolloutHeader {
            protocol_version: PROTOCOL_VERSION,
            actor_id: 1,
            seq: 5,
            policy_version: 9,
            num_steps: T,
            num_envs: E,
            obs_dim: D,
            num_episodes: 1,
            learner_start_unix_ms: 777,
            action_dim: 1,
            reserved: 0,
        };
        let mut payload = vec![0.0; c.layout.payload_len()];
        let s = c.layout.split_mut(&mut payload, 1).unwrap();
        for (i, o) in s.observations.iter_mut().enumerate() {
            *o = i as f32 * 0.1 - 1.0;
        }
        for (i, a) in s.actions.iter_mut().enumerate() {
            *a = (i % 2) as f32;
        }
        s.behavior_log_probs.fill(-0.69);
        s.behavior_values.fill(3.5);
        s.rewards.fill(1.0);
        let ended = 2 * E as usize + 1;
        s.terminated[ended] = 1.0;
        s.final_observations[ended * D as usize] = 0.25;
        s.episode_returns[0] = 12.0;
        s.episode_lengths[0] = 12.0;
        (header, payload)
    }

    fn check(
        f: impl FnOnce(&mut RolloutHeader, &mut Vec<f32>, &RolloutLayout),
    ) -> Result<(), Rejection> {
        let (mut h, mut p) = good();
        f(&mut h, &mut p, &ctx().layout);
        validate_rollout(&h, &p, &ctx())
    }

    #[test]
    fn good_rollout_passes() {
        assert_eq!(check(|_, _, _| {}), Ok(()));
        // Log-prob of exactly 0 and slightly above within tolerance pass; old versions pass.
        assert_eq!(
            check(|h, p, l| {
                p[l.behavior_log_probs().start] = 5e-6;
                h.policy_version = 0;
            }),
            Ok(())
        );
        // Terminated and truncated at the same step is still one episode.
        assert_eq!(
            check(|_, p, l| p[l.truncated().start + 2 * E as usize + 1] = 1.0),
            Ok(())
        );
    }

    #[test]
    fn each_bad_input_has_its_reason() {
        use Rejection::*;
        let te = (T * E) as usize;
        assert_eq!(
            check(|h, _, _| h.protocol_version += 1),
            Err(WrongProtocolVersion)
        );
        assert_eq!(
            check(|h, _, _| h.learner_start_unix_ms = 1),
            Err(WrongLearnerIncarnation)
        );
        assert_eq!(check(|h, _, _| h.actor_id = 2), Err(UnknownActor));
        assert_eq!(check(|h, _, _| h.obs_dim = 3), Err(WrongShape));
        assert_eq!(check(|h, _, _| h.num_steps = 5), Err(WrongShape));
        assert_eq!(
            check(|h, _, _| h.num_episodes = T * E + 1),
            Err(NumEpisodesTooLarge)
        );
        assert_eq!(
            check(|h, _, _| h.num_episodes = u32::MAX),
            Err(NumEpisodesTooLarge)
        );
        assert_eq!(
            check(|_, p, _| {
                p.pop();
            }),
            Err(WrongLength)
        );
        assert_eq!(check(|_, p, _| p.push(0.0)), Err(WrongLength));
        assert_eq!(
            check(|h, _, _| h.num_episodes = 2),
            Err(EpisodeCountMismatch)
        );
        assert_eq!(
            check(|h, _, _| h.num_episodes = 0),
            Err(EpisodeCountMismatch)
        );
        assert_eq!(
            check(|h, _, _| h.policy_version = 11),
            Err(FuturePolicyVersion)
        );
        assert_eq!(
            check(|_, p, l| p[l.rewards().start + 3] = f32::NAN),
            Err(NonFinite)
        );
        assert_eq!(
            check(|_, p, l| p[l.observations().end - 1] = f32::INFINITY),
            Err(NonFinite)
        );
        assert_eq!(
            check(|_, p, l| p[l.episode_lengths().start] = f32::NEG_INFINITY),
            Err(NonFinite)
        );
        assert_eq!(
            check(|_, p, l| p[l.actions().start] = 0.5),
            Err(NonIntegerAction)
        );
        assert_eq!(
            check(|_, p, l| p[l.actions().start + te - 1] = 2.0),
            Err(ActionOutOfRange)
        );
        assert_eq!(
            check(|_, p, l| p[l.actions().start] = -1.0),
            Err(ActionOutOfRange)
        );
        assert_eq!(check(|_, p, l| p[l.terminated().start] = 0.5), Err(BadFlag));
        assert_eq!(check(|_, p, l| p[l.truncated().start] = -1.0), Err(BadFlag));
        assert_eq!(
            check(|_, p, l| p[l.behavior_log_probs().start] = 0.01),
            Err(PositiveLogProb)
        );
        assert_eq!(
            check(|_, p, l| p[l.final_observations().start] = 1.0),
            Err(FinalObservationWithoutEnd)
        );
        assert_eq!(
            check(|_, p, l| p[l.terminated().start] = 1.0),
            Err(EpisodeCountMismatch)
        );
        assert_eq!(
            check(|_, p, l| p[l.terminated().start + 2 * E as usize + 1] = 0.0),
            // That step's final observation is now "without end".
            Err(FinalObservationWithoutEnd)
        );
        assert_eq!(
            check(|_, p, l| p[l.episode_lengths().start] = 0.0),
            Err(BadEpisodeLength)
        );
        assert_eq!(
            check(|_, p, l| p[l.episode_lengths().start] = 2.5),
            Err(BadEpisodeLength)
        );
        assert_eq!(
            check(|_, p, l| p[l.episode_lengths().start] = 1e9),
            Err(BadEpisodeLength)
        );
    }

    /// The environment's declared ranges: observations (and final observations) within the
    /// box, rewards within the reward range, episodes within the time limit, returns within
    /// time limit times the largest reward.
    #[test]
    fn finite_but_impossible_values_are_rejected() {
        use Rejection::*;
        let bounded = ValidationContext {
            bounds: ValueBounds {
                obs_low: vec![-5.0, -5.0],
                obs_high: vec![5.0, 5.0],
                reward_low: 0.0,
                reward_high: 1.0,
                max_episode_steps: 20,
            },
            ..ctx()
        };
        let run = |f: &dyn Fn(&mut RolloutHeader, &mut Vec<f32>, &RolloutLayout)| {
            let (mut h, mut p) = good();
            f(&mut h, &mut p, &bounded.layout);
            validate_rollout(&h, &p, &bounded)
        };
        // good() has observations in [-1, 1.3], rewards 1, one episode of 12 steps, return 12.
        assert_eq!(run(&|_, _, _| {}), Ok(()));
        assert_eq!(
            run(&|_, p, l| p[l.observations().start + 1] = 1e30),
            Err(ObservationOutOfRange)
        );
        assert_eq!(
            run(&|_, p, l| p[l.final_observations().start + (2 * E as usize + 1) * 2] = -6.0),
            Err(ObservationOutOfRange)
        );
        assert_eq!(
            run(&|_, p, l| p[l.rewards().start] = 1e38),
            Err(RewardOutOfRange)
        );
        assert_eq!(
            run(&|_, p, l| p[l.rewards().start] = -0.5),
            Err(RewardOutOfRange)
        );
        assert_eq!(
            run(&|_, p, l| p[l.episode_lengths().start] = 21.0),
            Err(BadEpisodeLength)
        );
        assert_eq!(
            run(&|_, p, l| p[l.episode_returns().start] = 1.2e37),
            Err(EpisodeReturnOutOfRange)
        );
        assert_eq!(
            run(&|_, p, l| p[l.episode_returns().start] = 20.5),
            Err(EpisodeReturnOutOfRange)
        );
    }

    /// Continuous actions: any finite component passes, and a positive log-density too
    /// (a narrow Gaussian); the discrete-only checks do not apply.
    #[test]
    fn continuous_actions_have_their_own_rules() {
        let layout = RolloutLayout::new(T, E, D, 2).unwrap();
        let ctx = ValidationContext {
            layout,
            action: ActionShape::Continuous { dim: 2 },
            ..ctx()
        };
        let (mut h, discrete_payload) = good();
        h.action_dim = 2;
        // Rebuild the payload in the wider layout from the discrete one's sections.
        let d = ctx_layout_payload(&layout, &discrete_payload);
        let run = |f: &dyn Fn(&mut Vec<f32>)| {
            let mut p = d.clone();
            f(&mut p);
            validate_rollout(&h, &p, &ctx)
        };
        assert_eq!(run(&|_| {}), Ok(()));
        assert_eq!(run(&|p| p[layout.actions().start] = -3.7), Ok(()));
        assert_eq!(run(&|p| p[layout.behavior_log_probs().start] = 2.5), Ok(()));
        assert_eq!(
            run(&|p| p[layout.actions().start + 1] = f32::NAN),
            Err(Rejection::NonFinite)
        );
        let mut narrow = h;
        narrow.action_dim = 1;
        assert_eq!(
            validate_rollout(&narrow, &d, &ctx),
            Err(Rejection::WrongShape)
        );
    }

    /// `payload` of the discrete test layout re-laid in `layout` (actions widened with
    /// copies of each action).
    fn ctx_layout_payload(layout: &RolloutLayout, payload: &[f32]) -> Vec<f32> {
        let narrow = ctx().layout;
        let src = narrow.split(payload, 1).unwrap();
        let mut out = vec![0f32; layout.payload_len()];
        let dst = layout.split_mut(&mut out, layout.max_episodes()).unwrap();
        dst.observations.copy_from_slice(src.observations);
        for (pair, a) in dst.actions.chunks_exact_mut(2).zip(src.actions) {
            pair.fill(*a * 0.25);
        }
        dst.behavior_log_probs
            .copy_from_slice(src.behavior_log_probs);
        dst.behavior_values.copy_from_slice(src.behavior_values);
        dst.rewards.copy_from_slice(src.rewards);
        dst.terminated.copy_from_slice(src.terminated);
        dst.truncated.copy_from_slice(src.truncated);
        dst.final_observations
            .copy_from_slice(src.final_observations);
        dst.episode_returns[0] = src.episode_returns[0];
        dst.episode_lengths[0] = src.episode_lengths[0];
        out
    }

    #[test]
    fn counts_and_names() {
        let mut c = RejectionCounts::new();
        assert_eq!(c.to_string(), "total=0");
        c.record(Rejection::NonFinite);
        c.record(Rejection::UnknownActor);
        c.record(Rejection::NonFinite);
        assert_eq!(c.get(Rejection::NonFinite), 2);
        assert_eq!(c.total(), 3);
        assert_eq!(c.to_string(), "total=3 (unknown_actor=1, non_finite=2)");
        let mut names: Vec<&str> = Rejection::ALL.iter().map(|r| r.as_str()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), Rejection::ALL.len());
        for (i, r) in Rejection::ALL.iter().enumerate() {
            assert_eq!(r.index(), i);
        }
    }

    /// The vectorized pass and the check-by-check pass agree on every input: valid
    /// rollouts with up to three random values changed (NaNs, fractions, negatives, flags).
    #[test]
    fn fast_pass_agrees_with_check_by_check() {
        let mut rng = XorShift(0x2545_F491_4F6C_DD1D);
        let c = ctx();
        let (mut outcomes, mut valid) = (std::collections::HashSet::new(), 0);
        for _ in 0..20_000 {
            let (_, mut payload) = good();
            for _ in 0..rng.next() % 4 {
                let at = (rng.next() % payload.len() as u64) as usize;
                payload[at] = rng.f32();
            }
            let s = c.layout.split(&payload, 1).unwrap();
            let fast = values_valid(&s, &payload, c.action, D as usize);
            let slow = first_bad_value(&s, &payload, c.action, D as usize);
            assert_eq!(fast, slow.ok(), "{payload:?}");
            valid += fast.is_some() as u32;
            outcomes.insert(slow);
        }
        // Both sides are reached, and most kinds of bad value.
        assert!(
            valid > 1000 && outcomes.len() >= 6,
            "{valid} valid, {outcomes:?}"
        );
    }

    struct XorShift(u64);
    impl XorShift {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }
        fn one_in(&mut self, n: u64) -> bool {
            self.next() % n < 1
        }
        fn u32_near(&mut self, typical: u32) -> u32 {
            match self.next() % 4 {
                0 => self.next() as u32,
                1 => typical,
                _ => (self.next() % (2 * typical as u64 + 2)) as u32,
            }
        }
        fn f32(&mut self) -> f32 {
            match self.next() % 8 {
                0 => f32::from_bits(self.next() as u32), // any bit pattern, NaNs included
                1 => 0.0,
                2 => 1.0,
                3 => -((self.next() % 1000) as f32) / 100.0,
                _ => (self.next() % 4) as f32,
            }
        }
    }

    #[test]
    fn never_panics_on_random_input() {
        let mut rng = XorShift(0x9E37_79B9_7F4A_7C15);
        let layouts = [
            RolloutLayout::new(1, 1, 1, 1).unwrap(),
            RolloutLayout::new(T, E, D, 1).unwrap(),
            RolloutLayout::new(7, 2, 5, 1).unwrap(),
        ];
        let mut seen = std::collections::HashSet::new();
        for i in 0..20_000 {
            let layout = layouts[i % layouts.len()];
            let ctx = ValidationContext {
                layout,
                action: crate::ActionShape::Discrete {
                    num_actions: rng.u32_near(3),
                },
                num_actors: rng.u32_near(2),
                current_policy_version: rng.next() % 8,
                learner_start_unix_ms: rng.next() % 3,
                bounds: ValueBounds::unbounded(layout.obs_dim() as usize),
            };
            let header = RolloutHeader {
                protocol_version: if rng.one_in(8) {
                    rng.next() as u32
                } else {
                    PROTOCOL_VERSION
                },
                actor_id: rng.u32_near(1),
                seq: rng.next(),
                policy_version: rng.next() % 9,
                num_steps: if rng.one_in(4) {
                    rng.u32_near(layout.num_steps())
                } else {
                    layout.num_steps()
                },
                num_envs: if rng.one_in(4) {
                    rng.u32_near(layout.num_envs())
                } else {
                    layout.num_envs()
                },
                obs_dim: if rng.one_in(4) {
                    rng.u32_near(layout.obs_dim())
                } else {
                    layout.obs_dim()
                },
                num_episodes: rng.u32_near(2),
                learner_start_unix_ms: ctx.learner_start_unix_ms ^ u64::from(rng.one_in(6)),
                action_dim: if rng.one_in(8) { rng.u32_near(1) } else { 1 },
                reserved: 0,
            };
            let len = match rng.next() % 4 {
                0 => (rng.next() % 300) as usize,
                _ => layout.payload_len(),
            };
            let payload: Vec<f32> = (0..len).map(|_| rng.f32()).collect();
            let result = validate_rollout(&header, &payload, &ctx);
            seen.insert(result);
        }
        // The generator reaches many distinct outcomes, so the fuzzing is not vacuous.
        assert!(seen.len() >= 8, "only {} outcomes: {seen:?}", seen.len());
    }
}
