//! An environment that only Python has (a MuJoCo task, a user's own `gymnasium.Env`): what
//! `python -m proxima_actor.describe ENV` says about it, parsed into the
//! [`proxima_envs::EnvSpec`] the learner builds its run spec and validation bounds from
//! when `proxima_envs` cannot make the environment.

use proxima_envs::{EnvSpec, Space};
use serde::{Deserialize, Serialize};

/// The JSON object `python -m proxima_actor.describe` prints. Unbounded values, and a
/// missing time limit, threshold or reward bound, are `null`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvDescription {
    /// What the actors make: a registered id, `module:Id` or the entry point `module:Class`.
    pub env_id: String,
    pub obs_dim: usize,
    pub obs_low: Vec<Option<f64>>,
    pub obs_high: Vec<Option<f64>>,
    pub action: ActionDescription,
    pub max_episode_steps: Option<u32>,
    pub reward_threshold: Option<f64>,
    pub reward_low: Option<f64>,
    pub reward_high: Option<f64>,
}

/// The action space: `Discrete(n)` or a 1-D `Box`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum ActionDescription {
    Discrete {
        n: usize,
    },
    Box {
        dim: usize,
        low: Vec<Option<f64>>,
        high: Vec<Option<f64>>,
    },
}

impl EnvDescription {
    /// Parses and checks describe's output (sizes agree, a time limit is there: an episode
    /// without one could make a greedy evaluation run for ever).
    pub fn from_json(text: &str) -> Result<Self, String> {
        let d: Self = serde_json::from_str(text)
            .map_err(|e| format!("not an environment description: {e}"))?;
        let id = &d.env_id;
        if d.obs_dim == 0 || d.obs_low.len() != d.obs_dim || d.obs_high.len() != d.obs_dim {
            return Err(format!(
                "{id}: {} observation values with {} lower and {} upper bounds",
                d.obs_dim,
                d.obs_low.len(),
                d.obs_high.len()
            ));
        }
        match &d.action {
            ActionDescription::Discrete { n } if *n < 1 => {
                return Err(format!("{id}: a Discrete action space needs n >= 1"))
            }
            ActionDescription::Box { dim, low, high }
                if *dim == 0 || low.len() != *dim || high.len() != *dim =>
            {
                return Err(format!(
                    "{id}: a Box action of {dim} values with {} lower and {} upper bounds",
                    low.len(),
                    high.len()
                ))
            }
            _ => {}
        }
        if d.max_episode_steps.is_none_or(|n| n == 0) {
            return Err(format!(
                "{id} has no time limit; give one with --max-episode-steps N (greedy \
                 evaluations must end)"
            ));
        }
        Ok(d)
    }

    /// The [`EnvSpec`] of this environment: unbounded values become infinities, a missing
    /// threshold NaN (the configuration must then set `reward_threshold`).
    pub fn env_spec(&self) -> EnvSpec {
        fn bound(v: &[Option<f64>], inf: f32) -> Vec<f32> {
            v.iter().map(|b| b.map_or(inf, |x| x as f32)).collect()
        }
        let action_space = match &self.action {
            ActionDescription::Discrete { n } => Space::Discrete { n: *n },
            ActionDescription::Box { low, high, .. } => Space::Box {
                low: bound(low, f32::NEG_INFINITY),
                high: bound(high, f32::INFINITY),
            },
        };
        let reward_range = (
            self.reward_low.unwrap_or(f64::NEG_INFINITY),
            self.reward_high.unwrap_or(f64::INFINITY),
        );
        let max_episode_steps = self.max_episode_steps.unwrap_or(u32::MAX);
        let max_episode_return = if reward_range.1.is_finite() {
            reward_range.1.max(0.0) * max_episode_steps as f64
        } else {
            f64::INFINITY
        };
        EnvSpec {
            // EnvSpec names built-in environments by a static id; one description per
            // process is leaked for it (a few bytes, alive for the run anyway).
            id: Box::leak(self.env_id.clone().into_boxed_str()),
            observation_space: Space::Box {
                low: bound(&self.obs_low, f32::NEG_INFINITY),
                high: bound(&self.obs_high, f32::INFINITY),
            },
            action_space,
            max_episode_steps,
            reward_threshold: self.reward_threshold.unwrap_or(f64::NAN),
            reward_range,
            max_episode_return,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PENDULUM: &str = r#"{"env_id": "InvertedPendulum-v5", "obs_dim": 4, "obs_low": [null, null, null, null], "obs_high": [null, null, null, null], "action": {"kind": "box", "dim": 1, "low": [-3.0], "high": [3.0]}, "max_episode_steps": 1000, "reward_threshold": 950.0, "reward_low": null, "reward_high": null}"#;

    #[test]
    fn describe_output_becomes_an_env_spec() {
        let d = EnvDescription::from_json(PENDULUM).unwrap();
        let s = d.env_spec();
        assert_eq!(s.id, "InvertedPendulum-v5");
        assert_eq!(s.observation_space.dim(), 4);
        assert_eq!(
            s.action_space,
            Space::Box {
                low: vec![-3.0],
                high: vec![3.0]
            }
        );
        assert_eq!((s.max_episode_steps, s.reward_threshold), (1000, 950.0));
        assert_eq!(s.reward_range, (f64::NEG_INFINITY, f64::INFINITY));
        assert!(s.max_episode_return.is_infinite());
        let corridor = r#"{"env_id": "toy_envs:Corridor", "obs_dim": 2, "obs_low": [0.0, 0.0], "obs_high": [1.0, 1.0], "action": {"kind": "discrete", "n": 2}, "max_episode_steps": 50, "reward_threshold": null, "reward_low": -0.01, "reward_high": 1.0}"#;
        let s = EnvDescription::from_json(corridor).unwrap().env_spec();
        assert_eq!(s.action_space, Space::Discrete { n: 2 });
        assert!(s.reward_threshold.is_nan());
        assert_eq!(s.max_episode_return, 50.0);
    }

    #[test]
    fn a_description_without_time_limit_or_with_wrong_sizes_is_refused() {
        let no_limit =
            PENDULUM.replace("\"max_episode_steps\": 1000", "\"max_episode_steps\": null");
        let e = EnvDescription::from_json(&no_limit).unwrap_err();
        assert!(e.contains("--max-episode-steps"), "{e}");
        let short = PENDULUM.replace("\"obs_dim\": 4", "\"obs_dim\": 5");
        assert!(EnvDescription::from_json(&short).is_err());
        assert!(EnvDescription::from_json("{}").is_err());
    }
}
