//! [`RunSpec`]: what the learner announces about the run, encoded with bincode 2 (serde) and
//! carried as `[u8]` on the `run_spec` service.

use serde::{Deserialize, Serialize};

use crate::error::ProtocolError;
use crate::layout::RolloutLayout;
use crate::{MAX_ACTORS, PROTOCOL_VERSION};

/// Largest encoded [`RunSpec`], in bytes (also the run-spec service's slice length).
pub const MAX_RUN_SPEC_BYTES: usize = 16 * 1024;

/// Largest parameter count a weights message may carry (2^28 f32 = 1 GiB).
pub const MAX_PARAMS: u64 = 1 << 28;

/// Largest action count: action indices travel as f32, which is exact up to 2^24.
pub const MAX_ACTIONS: u32 = 1 << 24;

/// Longest [`RunSpec::env_id`], in bytes.
pub const MAX_ENV_ID_LEN: usize = 128;

/// Largest dimension of a continuous action.
pub const MAX_ACTION_DIM: u32 = 1 << 16;

/// The actions of a run as they travel: their kind and size. A discrete action is one
/// integer-valued f32 in `0..num_actions`; a continuous one is `dim` f32 values, the sample
/// as drawn (the actor clips a copy to the action space before stepping; the learner scores
/// the unclipped one, as CleanRL and Stable-Baselines3 do).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ActionShape {
    /// Gymnasium `Discrete(num_actions)`.
    Discrete {
        /// Number of actions.
        num_actions: u32,
    },
    /// Gymnasium `Box` of shape `(dim,)`.
    Continuous {
        /// Components per action.
        dim: u32,
    },
}

impl ActionShape {
    /// Values per action in a rollout: 1, or `dim`.
    pub fn wire_dim(&self) -> u32 {
        match *self {
            ActionShape::Discrete { .. } => 1,
            ActionShape::Continuous { dim } => dim,
        }
    }
}

impl std::fmt::Display for ActionShape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ActionShape::Discrete { num_actions } => write!(f, "Discrete({num_actions})"),
            ActionShape::Continuous { dim } => write!(f, "Box(shape=({dim},))"),
        }
    }
}

/// The learner's description of a run. Actors read it before acting and exit with a clear
/// message when they cannot match it.
///
/// Wire format: bincode 2 `standard()` config (varint integers), fields in this order, with
/// `protocol_version` first so that a peer of any version can read it and report a mismatch.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunSpec {
    /// [`PROTOCOL_VERSION`] of the learner that wrote the spec.
    pub protocol_version: u32,
    /// The run name (see [`crate::run::validate_run_name`]).
    pub run_name: String,
    /// Environment id, e.g. `"CartPole-v1"`.
    pub env_id: String,
    /// Length of one observation vector (f32 elements).
    pub obs_dim: u32,
    /// The actions' kind and size.
    pub action: ActionShape,
    /// The policy architecture as JSON text; opaque to this crate.
    pub policy_json: String,
    /// Length of the flat parameter vector carried by the weights service.
    pub num_params: u64,
    /// Number of actors in the run; actor ids are `0..num_actors`.
    pub num_actors: u32,
    /// Environments stepped by each actor (E).
    pub num_envs: u32,
    /// Steps per rollout (T).
    pub rollout_steps: u32,
    /// `true`: every actor waits for the weights of the next version after each rollout.
    pub synchronous: bool,
    /// How many rollouts an actor may publish per weights version it holds before it waits for
    /// newer weights (at least 1).
    pub segments_per_version: u32,
    /// Base seed of the run; actors derive their env seeds from it and their actor id.
    pub seed: u64,
    /// Process id of the learner.
    pub learner_pid: u32,
    /// Start time of the learner process, ms since the Unix epoch; identifies the learner
    /// incarnation (a restarted learner has another value).
    pub learner_start_unix_ms: u64,
}

fn bincode_config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_RUN_SPEC_BYTES>()
}

impl RunSpec {
    /// The rollout layout this spec implies: T = `rollout_steps`, E = `num_envs`, `obs_dim`
    /// and the action's wire dimension.
    pub fn layout(&self) -> Result<RolloutLayout, ProtocolError> {
        RolloutLayout::new(
            self.rollout_steps,
            self.num_envs,
            self.obs_dim,
            self.action.wire_dim(),
        )
    }

    /// Checks every field's range (and the protocol version).
    pub fn validate(&self) -> Result<(), ProtocolError> {
        let bad = |field: &'static str, problem: String| {
            Err(ProtocolError::BadRunSpec { field, problem })
        };
        if self.protocol_version != PROTOCOL_VERSION {
            return Err(ProtocolError::VersionMismatch {
                ours: PROTOCOL_VERSION,
                theirs: self.protocol_version,
            });
        }
        if let Err(e) = crate::run::validate_run_name(&self.run_name) {
            return bad("run_name", e.to_string());
        }
        if self.env_id.is_empty() || self.env_id.len() > MAX_ENV_ID_LEN {
            return bad(
                "env_id",
                format!(
                    "must be 1 to {MAX_ENV_ID_LEN} bytes, is {}",
                    self.env_id.len()
                ),
            );
        }
        match self.action {
            ActionShape::Discrete { num_actions }
                if num_actions < 2 || num_actions > MAX_ACTIONS =>
            {
                return bad(
                    "action",
                    format!("Discrete needs 2 to {MAX_ACTIONS} actions, has {num_actions}"),
                );
            }
            ActionShape::Continuous { dim } if dim == 0 || dim > MAX_ACTION_DIM => {
                return bad(
                    "action",
                    format!(
                        "a continuous action needs 1 to {MAX_ACTION_DIM} components, has {dim}"
                    ),
                );
            }
            _ => {}
        }
        if self.num_params == 0 || self.num_params > MAX_PARAMS {
            return bad(
                "num_params",
                format!("must be 1 to {MAX_PARAMS}, is {}", self.num_params),
            );
        }
        if self.num_actors == 0 || self.num_actors > MAX_ACTORS {
            return bad(
                "num_actors",
                format!(
                    "must be 1 to MAX_ACTORS = {MAX_ACTORS}, is {}",
                    self.num_actors
                ),
            );
        }
        if self.segments_per_version == 0 {
            return bad("segments_per_version", "must be at least 1".into());
        }
        if let Err(e) = self.layout() {
            return bad("rollout_steps/num_envs/obs_dim", e.to_string());
        }
        Ok(())
    }

    /// Validates and encodes the spec (bincode 2, standard config).
    pub fn encode(&self) -> Result<Vec<u8>, ProtocolError> {
        self.validate()?;
        let bytes =
            bincode::serde::encode_to_vec(self, bincode::config::standard()).map_err(|e| {
                ProtocolError::RunSpecEncode {
                    detail: e.to_string(),
                }
            })?;
        if bytes.len() > MAX_RUN_SPEC_BYTES {
            return Err(ProtocolError::RunSpecEncode {
                detail: format!(
                    "{} bytes encoded, at most {MAX_RUN_SPEC_BYTES} fit the run-spec service \
                     (is policy_json that large?)",
                    bytes.len()
                ),
            });
        }
        Ok(bytes)
    }

    /// Decodes and validates received bytes. The protocol version is read first, so a spec of
    /// another version gives [`ProtocolError::VersionMismatch`] even if its layout changed.
    pub fn decode(bytes: &[u8]) -> Result<RunSpec, ProtocolError> {
        let decode_err = |detail: String| ProtocolError::RunSpecDecode {
            len: bytes.len(),
            detail,
        };
        let (version, _) = bincode::serde::decode_from_slice::<u32, _>(bytes, bincode_config())
            .map_err(|e| decode_err(format!("no protocol version: {e}")))?;
        if version != PROTOCOL_VERSION {
            return Err(ProtocolError::VersionMismatch {
                ours: PROTOCOL_VERSION,
                theirs: version,
            });
        }
        let (spec, used) = bincode::serde::decode_from_slice::<RunSpec, _>(bytes, bincode_config())
            .map_err(|e| decode_err(e.to_string()))?;
        if used != bytes.len() {
            return Err(decode_err(format!(
                "{} trailing bytes after the spec",
                bytes.len() - used
            )));
        }
        spec.validate()?;
        Ok(spec)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn sample_spec() -> RunSpec {
        RunSpec {
            protocol_version: PROTOCOL_VERSION,
            run_name: "unit".into(),
            env_id: "CartPole-v1".into(),
            obs_dim: 4,
            action: ActionShape::Discrete { num_actions: 2 },
            policy_json: r#"{"hidden":[64,64]}"#.into(),
            num_params: 9_000,
            num_actors: 2,
            num_envs: 16,
            rollout_steps: 64,
            synchronous: false,
            segments_per_version: 2,
            seed: 42,
            learner_pid: 1234,
            learner_start_unix_ms: 1_700_000_000_000,
        }
    }

    #[test]
    fn round_trip() {
        let spec = sample_spec();
        let bytes = spec.encode().unwrap();
        assert_eq!(RunSpec::decode(&bytes).unwrap(), spec);
        let continuous = RunSpec {
            action: ActionShape::Continuous { dim: 3 },
            ..sample_spec()
        };
        let back = RunSpec::decode(&continuous.encode().unwrap()).unwrap();
        assert_eq!(back, continuous);
        assert_eq!(back.layout().unwrap().action_dim(), 3);
    }

    #[test]
    fn version_mismatch_is_reported_with_both_numbers() {
        let mut spec = sample_spec();
        spec.protocol_version = PROTOCOL_VERSION + 6;
        let bytes = bincode::serde::encode_to_vec(&spec, bincode_config()).unwrap();
        match RunSpec::decode(&bytes) {
            Err(ProtocolError::VersionMismatch { ours, theirs }) => {
                assert_eq!(ours, PROTOCOL_VERSION);
                assert_eq!(theirs, PROTOCOL_VERSION + 6);
            }
            other => panic!("expected VersionMismatch, got {other:?}"),
        }
        // A future version whose body no longer parses still reports the version.
        let mut junk =
            bincode::serde::encode_to_vec(PROTOCOL_VERSION + 1, bincode_config()).unwrap();
        junk.extend_from_slice(&[0xff; 3]);
        assert!(matches!(
            RunSpec::decode(&junk),
            Err(ProtocolError::VersionMismatch { .. })
        ));
        assert!(spec.encode().is_err());
    }

    #[test]
    fn garbage_and_bad_fields_are_rejected() {
        assert!(matches!(
            RunSpec::decode(&[]),
            Err(ProtocolError::RunSpecDecode { .. })
        ));
        let mut bytes = sample_spec().encode().unwrap();
        bytes.push(0);
        assert!(matches!(
            RunSpec::decode(&bytes),
            Err(ProtocolError::RunSpecDecode { .. })
        ));
        let bytes = sample_spec().encode().unwrap();
        assert!(RunSpec::decode(&bytes[..bytes.len() - 1]).is_err());

        type Mutation = (&'static str, fn(&mut RunSpec));
        let cases: [Mutation; 9] = [
            ("num_actors", |s| s.num_actors = MAX_ACTORS + 1),
            ("num_actors", |s| s.num_actors = 0),
            ("action", |s| {
                s.action = ActionShape::Discrete { num_actions: 1 }
            }),
            ("action", |s| s.action = ActionShape::Continuous { dim: 0 }),
            ("action", |s| {
                s.action = ActionShape::Continuous {
                    dim: MAX_ACTION_DIM + 1,
                }
            }),
            ("num_params", |s| s.num_params = 0),
            ("segments_per_version", |s| s.segments_per_version = 0),
            ("run_name", |s| s.run_name = "a b".into()),
            ("rollout_steps/num_envs/obs_dim", |s| s.obs_dim = 0),
        ];
        for (field, mutate) in cases {
            let mut spec = sample_spec();
            mutate(&mut spec);
            match spec.encode() {
                Err(ProtocolError::BadRunSpec { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: expected BadRunSpec, got {other:?}"),
            }
        }
        let mut spec = sample_spec();
        spec.policy_json = "x".repeat(MAX_RUN_SPEC_BYTES);
        assert!(matches!(
            spec.encode(),
            Err(ProtocolError::RunSpecEncode { .. })
        ));
    }
}
