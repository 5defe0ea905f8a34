//! Fixed-layout types that travel in shared memory: the user headers of the weights and
//! rollout services, the control message, and the evaluation request and result headers.
//!
//! All are `#[repr(C)]` with explicit padding fields (no implicit padding bytes) and a pinned
//! iceoryx2 type name carrying the protocol version, so a process built from another protocol
//! version fails at service open (`IncompatibleTypes`) instead of misreading memory.

use iceoryx2::prelude::ZeroCopySend;

/// User header of one weights sample; the payload is `[f32; num_params]` in the policy's
/// fixed parameter order.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("proxima::WeightsHeader/v1")]
#[repr(C)]
pub struct WeightsHeader {
    /// [`crate::PROTOCOL_VERSION`] of the learner.
    pub protocol_version: u32,
    /// Always 0 (explicit padding).
    pub _reserved: u32,
    /// Policy version of these weights (0 = initial weights; +1 per update).
    pub version: u64,
    /// Number of f32 parameters in the payload.
    pub num_params: u64,
    /// The publishing learner's start time, ms since the Unix epoch (learner incarnation).
    pub learner_start_unix_ms: u64,
}

/// User header of one rollout sample; the payload layout is
/// [`RolloutLayout`](crate::RolloutLayout) for (`num_steps`, `num_envs`, `obs_dim`,
/// `action_dim`) with
/// `num_episodes` finished episodes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("proxima::RolloutHeader/v2")]
#[repr(C)]
pub struct RolloutHeader {
    /// [`crate::PROTOCOL_VERSION`] of the actor.
    pub protocol_version: u32,
    /// Publishing actor, `0..RunSpec::num_actors`.
    pub actor_id: u32,
    /// Per-actor sequence number, +1 per rollout published (starts at 0).
    pub seq: u64,
    /// Policy version of the weights that acted in this rollout.
    pub policy_version: u64,
    /// T: steps per env.
    pub num_steps: u32,
    /// E: envs.
    pub num_envs: u32,
    /// Observation vector length.
    pub obs_dim: u32,
    /// Episodes that finished in this rollout (length of the two episode sections).
    pub num_episodes: u32,
    /// `learner_start_unix_ms` of the run spec the actor follows (learner incarnation).
    pub learner_start_unix_ms: u64,
    /// Values per action (1 for a discrete action).
    pub action_dim: u32,
    /// Zero; keeps the header a multiple of 8 bytes without implicit padding.
    pub reserved: u32,
}

/// [`ControlMessage::command`]: stop the run; actors exit cleanly.
pub const COMMAND_STOP: u32 = 1;

/// [`ControlMessage::command`]: the learner's batch is short of rollouts of the weights
/// version in [`ControlMessage::reason`]: an actor that holds that version and has published
/// its `segments_per_version` rollouts of it may publish as many again. The learner sends
/// it when no rollout has come for a while (a host or an actor vanished, a rollout was lost
/// on the way), so the actors that remain fill the batch instead of the run hanging.
pub const COMMAND_REFILL: u32 = 2;

/// Values of [`ControlMessage::reason`]. Informational: every reason means "stop".
pub mod stop_reason {
    /// No reason given.
    pub const UNSPECIFIED: u32 = 0;
    /// The policy solved the environment.
    pub const SOLVED: u32 = 1;
    /// The step or iteration budget is spent.
    pub const BUDGET_SPENT: u32 = 2;
    /// Ctrl-C / SIGTERM.
    pub const INTERRUPTED: u32 = 3;
    /// A fatal error in the learner or launcher.
    pub const FATAL_ERROR: u32 = 4;

    /// Human-readable name of a reason code.
    pub fn name(reason: u32) -> &'static str {
        match reason {
            UNSPECIFIED => "unspecified",
            SOLVED => "solved",
            BUDGET_SPENT => "budget_spent",
            INTERRUPTED => "interrupted",
            FATAL_ERROR => "fatal_error",
            _ => "unknown",
        }
    }
}

/// A control message (fixed size, 24 bytes).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("proxima::ControlMessage/v1")]
#[repr(C)]
pub struct ControlMessage {
    /// [`crate::PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// [`COMMAND_STOP`] or [`COMMAND_REFILL`]; other values are ignored by receivers.
    pub command: u32,
    /// The sending learner's start time; 0 when sent by the launcher or a tool, meaning "stop,
    /// whichever learner incarnation you follow".
    pub learner_start_unix_ms: u64,
    /// [`COMMAND_STOP`]: one of [`stop_reason`]. [`COMMAND_REFILL`]: the weights version
    /// that is short of rollouts (a run's versions count its updates, far below 2^32).
    pub reason: u32,
    /// Always 0 (explicit padding).
    pub _reserved: u32,
}

/// User header of one evaluation request (`proxima/eval_requests`): "play `num_episodes`
/// fresh greedy episodes of these weights, episode `k` seeded `first_seed + k`". The payload
/// is the weights, `[f32; num_params]` in the policy's parameter order. A request with
/// `num_episodes = 0` cancels the one being played.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("proxima::EvalRequest/v1")]
#[repr(C)]
pub struct EvalRequest {
    /// [`crate::PROTOCOL_VERSION`] of the learner.
    pub protocol_version: u32,
    /// Episodes to play (0: cancel).
    pub num_episodes: u32,
    /// The requesting learner's incarnation (as in its run spec).
    pub learner_start_unix_ms: u64,
    /// Distinct per request of one learner incarnation (+1 each).
    pub request_id: u64,
    /// Policy version of the weights (informational).
    pub policy_version: u64,
    /// Seed of episode 0; episode `k` is reset with `first_seed + k`.
    pub first_seed: u64,
    /// Number of f32 parameters in the payload.
    pub num_params: u64,
}

/// User header of one evaluation result (`proxima/eval_results`); the payload is
/// `num_results` triples `(episode index k, return, length)` as f32 (at least one f32 is
/// sent, zero when `num_results` is 0). Results stream as episodes end; `done = 1` on the
/// last one of a request, when all `num_episodes` were played.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("proxima::EvalResultHeader/v1")]
#[repr(C)]
pub struct EvalResultHeader {
    /// [`crate::PROTOCOL_VERSION`] of the evaluator.
    pub protocol_version: u32,
    /// The evaluator's id (its `--actor-id`).
    pub evaluator_id: u32,
    /// The request's `learner_start_unix_ms`.
    pub learner_start_unix_ms: u64,
    /// The request answered.
    pub request_id: u64,
    /// The request's policy version.
    pub policy_version: u64,
    /// Triples in the payload.
    pub num_results: u32,
    /// 1 when every episode of the request has been played and sent.
    pub done: u32,
    /// Episodes of the request played so far by this evaluator.
    pub episodes_played: u32,
    /// Always 0 (explicit padding).
    pub _reserved: u32,
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{align_of, size_of};

    #[test]
    fn sizes_have_no_implicit_padding() {
        assert_eq!(size_of::<WeightsHeader>(), 32);
        assert_eq!(size_of::<RolloutHeader>(), 56);
        assert_eq!(size_of::<ControlMessage>(), 24);
        assert_eq!(size_of::<EvalRequest>(), 48);
        assert_eq!(size_of::<EvalResultHeader>(), 48);
        assert_eq!(align_of::<RolloutHeader>(), 8);
    }

    #[test]
    fn type_names_are_pinned() {
        use iceoryx2::prelude::ZeroCopySend;
        assert_eq!(
            unsafe { <RolloutHeader as ZeroCopySend>::type_name() },
            "proxima::RolloutHeader/v2"
        );
        assert_eq!(
            unsafe { <WeightsHeader as ZeroCopySend>::type_name() },
            "proxima::WeightsHeader/v1"
        );
        assert_eq!(stop_reason::name(stop_reason::SOLVED), "solved");
        assert_eq!(stop_reason::name(99), "unknown");
    }
}
