//! The seam between an action distribution and an environment's action space.
//!
//! A policy's actions come out as f32 values, `action_dim` per environment: an index for a
//! categorical policy, the sample's components for a Gaussian one. The rollout keeps them
//! exactly as drawn (the learner scores the sample it was given). The environment gets
//! them as its space wants them: an `i64` index, or each component clipped to the box's
//! bounds, as CleanRL's `ClipAction` and Stable-Baselines3 do; the log-probability stays
//! that of the unclipped sample.

use proxima_envs::{EnvError, Space, VecEnv};
use proxima_policy::ActionDistribution;
use proxima_protocol::ActionShape;

/// The distribution a policy for `space` uses: categorical for `Discrete`, a diagonal
/// Gaussian over the box's components for `Box`.
pub fn distribution_for(space: &Space) -> ActionDistribution {
    match space {
        Space::Discrete { n } => ActionDistribution::Categorical { num_actions: *n },
        Space::Box { low, .. } => ActionDistribution::DiagGaussian {
            action_dim: low.len(),
        },
    }
}

/// How the actions of `dist` travel in a rollout.
pub fn action_shape(dist: ActionDistribution) -> ActionShape {
    match dist {
        ActionDistribution::Categorical { num_actions } => ActionShape::Discrete {
            num_actions: num_actions as u32,
        },
        ActionDistribution::DiagGaussian { action_dim } => ActionShape::Continuous {
            dim: action_dim as u32,
        },
    }
}

/// Steps a [`VecEnv`] with the actions of a distribution: `[E * action_dim]` f32 values,
/// converted to indices or clipped to the box into buffers of its own.
#[derive(Debug, Clone)]
pub struct ActionStepper {
    dist: ActionDistribution,
    /// `[action_dim]` the box's bounds (empty for a discrete space).
    low: Vec<f32>,
    high: Vec<f32>,
    indices: Vec<i64>,
    clipped: Vec<f32>,
}

impl ActionStepper {
    /// A stepper for `num_envs` environments of `space` acted on by `dist`; an error when
    /// the distribution does not fit the space.
    pub fn new(dist: ActionDistribution, space: &Space, num_envs: usize) -> Result<Self, String> {
        if distribution_for(space) != dist {
            return Err(format!(
                "a {dist} policy cannot act in the action space {space}"
            ));
        }
        let (low, high) = match space {
            Space::Box { low, high } => (low.clone(), high.clone()),
            Space::Discrete { .. } => (Vec::new(), Vec::new()),
        };
        Ok(Self {
            dist,
            indices: vec![0; num_envs],
            clipped: vec![0.0; num_envs * low.len()],
            low,
            high,
        })
    }

    /// Steps every environment of `envs` with `actions` (`[E * action_dim]`, E the envs it
    /// holds now: at most the `num_envs` the stepper was made for, fewer once an evaluation
    /// dropped the finished ones with `VecEnv::keep_only`).
    pub fn step(&mut self, envs: &mut VecEnv, actions: &[f32]) -> Result<(), EnvError> {
        let n = envs.num_envs().min(self.indices.len());
        match self.dist {
            ActionDistribution::Categorical { .. } => {
                let indices = &mut self.indices[..n];
                for (i, a) in indices.iter_mut().zip(actions) {
                    *i = *a as i64;
                }
                envs.step_discrete(indices)
            }
            ActionDistribution::DiagGaussian { action_dim } => {
                let clipped = &mut self.clipped[..n * action_dim];
                for (dst, src) in clipped
                    .chunks_exact_mut(action_dim)
                    .zip(actions.chunks_exact(action_dim))
                {
                    clip_to_box(src, &self.low, &self.high, dst);
                }
                envs.step_continuous(clipped)
            }
        }
    }
}

/// `dst[i] = clamp(src[i], low[i], high[i])`.
pub fn clip_to_box(src: &[f32], low: &[f32], high: &[f32], dst: &mut [f32]) {
    for (((d, s), lo), hi) in dst.iter_mut().zip(src).zip(low).zip(high) {
        *d = s.clamp(*lo, *hi);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distributions_and_shapes_follow_the_space() {
        let d = distribution_for(&Space::Discrete { n: 3 });
        assert_eq!(d, ActionDistribution::Categorical { num_actions: 3 });
        assert_eq!(action_shape(d), ActionShape::Discrete { num_actions: 3 });
        let b = Space::Box {
            low: vec![-2.0],
            high: vec![2.0],
        };
        let g = distribution_for(&b);
        assert_eq!(g, ActionDistribution::DiagGaussian { action_dim: 1 });
        assert_eq!(action_shape(g), ActionShape::Continuous { dim: 1 });
        assert!(ActionStepper::new(d, &b, 1).is_err());
    }

    #[test]
    fn clipping_by_hand() {
        let mut out = [0.0; 3];
        clip_to_box(
            &[-3.0, 0.5, 9.0],
            &[-1.0, -1.0, -2.0],
            &[1.0, 1.0, 2.0],
            &mut out,
        );
        assert_eq!(out, [-1.0, 0.5, 2.0]);
    }

    /// A Gaussian sample beyond Pendulum's torque bound steps the environment with the bound.
    #[test]
    fn continuous_samples_are_clipped_before_stepping() {
        let mut a = VecEnv::new("Pendulum-v1", 1).unwrap();
        let mut b = VecEnv::new("Pendulum-v1", 1).unwrap();
        a.reset(Some(3));
        b.reset(Some(3));
        let space = a.spec().action_space.clone();
        let mut stepper = ActionStepper::new(distribution_for(&space), &space, 1).unwrap();
        stepper.step(&mut a, &[7.5]).unwrap();
        b.step_continuous(&[2.0]).unwrap();
        assert_eq!(a.observations(), b.observations());
        assert_eq!(a.rewards(), b.rewards());
    }
}
