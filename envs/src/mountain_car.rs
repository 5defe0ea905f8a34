//! Gymnasium 1.x `MountainCar-v0`, reproduced bit for bit (the `TimeLimit(200)` wrapper
//! included).
//!
//! The state `[position, velocity]` (m, m/step) is `f64` throughout, as in Gymnasium (its
//! reset array is float64 and the step works on numpy float64 scalars). One step, in
//! Gymnasium's order: `velocity += (action - 1) * FORCE + cos(3 * position) * (-GRAVITY)`,
//! clip the velocity to `[-MAX_SPEED, MAX_SPEED]`, `position += velocity`, clip the position
//! to `[MIN_POSITION, MAX_POSITION]`, and stop the car (velocity 0) when it sits at the left
//! wall moving left. It terminates when `position >= GOAL_POSITION` and
//! `velocity >= GOAL_VELOCITY`; the reward is -1 on every step. The observation is the state
//! cast to `f32`. `cos` is the platform's (Gymnasium calls `math.cos`).
//!
//! Reset draws the position uniformly from `[-0.6, -0.4)` with this env's own [`StdRng`]
//! (velocity 0); seeded runs repeat exactly, but numpy's generator is not reproduced.

use std::sync::LazyLock;

use rand::rngs::StdRng;
use rand::SeedableRng;

use crate::common::{invalid_action, needs_reset, uniform};
use crate::env::{Env, EnvError, EnvSpec, StepResult};
use crate::space::{Action, Space};

/// Left end of the track, m (`min_position`).
pub const MIN_POSITION: f64 = -1.2;
/// Right end of the track, m (`max_position`).
pub const MAX_POSITION: f64 = 0.6;
/// Bound of the speed, m per step (`max_speed`).
pub const MAX_SPEED: f64 = 0.07;
/// Position of the flag, m (`goal_position`).
pub const GOAL_POSITION: f64 = 0.5;
/// Minimum velocity at the flag to terminate (`goal_velocity`, the default 0).
pub const GOAL_VELOCITY: f64 = 0.0;
/// Velocity change of one push, per step (`force`).
pub const FORCE: f64 = 0.001;
/// Gravity's factor on `cos(3 * position)`, per step (`gravity`).
pub const GRAVITY: f64 = 0.0025;
/// `TimeLimit` of `MountainCar-v0`.
pub const MAX_EPISODE_STEPS: u32 = 200;
/// Bounds of the reset position, `[RESET_LOW, RESET_HIGH)`.
pub const RESET_LOW: f64 = -0.6;
pub const RESET_HIGH: f64 = -0.4;

static SPEC: LazyLock<EnvSpec> = LazyLock::new(|| EnvSpec {
    id: MountainCar::ID,
    observation_space: Space::Box {
        low: vec![MIN_POSITION as f32, -MAX_SPEED as f32],
        high: vec![MAX_POSITION as f32, MAX_SPEED as f32],
    },
    action_space: Space::Discrete { n: 3 },
    max_episode_steps: MAX_EPISODE_STEPS,
    reward_threshold: -110.0,
    // -1 on every step, the terminating one included.
    reward_range: (-1.0, -1.0),
    max_episode_return: -1.0,
});

/// What [`MountainCar::step_discrete`] returns: `(observation, reward, terminated, truncated)`.
pub type MountainCarStep = ([f32; 2], f64, bool, bool);

/// numpy's `np.clip(x, lo, hi)` of a float64 scalar (NaN stays NaN).
#[inline(always)]
pub(crate) fn clip(x: f64, lo: f64, hi: f64) -> f64 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

/// One step of Gymnasium's dynamics; `action` in 0..3 (push left, none, right).
#[inline(always)]
fn dynamics([position, velocity]: [f64; 2], action: i64) -> [f64; 2] {
    let mut velocity =
        velocity + ((action - 1) as f64 * FORCE + (3.0 * position).cos() * (-GRAVITY));
    velocity = clip(velocity, -MAX_SPEED, MAX_SPEED);
    let mut position = position + velocity;
    position = clip(position, MIN_POSITION, MAX_POSITION);
    if position == MIN_POSITION && velocity < 0.0 {
        velocity = 0.0;
    }
    [position, velocity]
}

/// `MountainCar-v0` with its `TimeLimit`. Starts un-reset: call [`Env::reset`] (or
/// [`MountainCar::reset_to`]) before stepping, otherwise `step` gives
/// [`EnvError::NeedsReset`].
#[derive(Clone, Debug)]
pub struct MountainCar {
    /// `[position, velocity]`.
    state: [f64; 2],
    obs: [f32; 2],
    elapsed: u32,
    needs_reset: bool,
    rng: StdRng,
}

impl Default for MountainCar {
    fn default() -> Self {
        Self::new()
    }
}

impl MountainCar {
    pub const ID: &'static str = "MountainCar-v0";

    /// A new, un-reset env whose generator is seeded from OS entropy; `reset(Some(seed))`
    /// reseeds it.
    pub fn new() -> Self {
        MountainCar {
            state: [0.0; 2],
            obs: [0.0; 2],
            elapsed: 0,
            needs_reset: true,
            rng: StdRng::from_os_rng(),
        }
    }

    /// The spec (also available through [`Env::spec`]).
    pub fn spec_static() -> &'static EnvSpec {
        &SPEC
    }

    /// Puts the env in `state` (`[position, velocity]`) with 0 elapsed steps (the rng is
    /// untouched); returns the observation. For tests and golden replays.
    pub fn reset_to(&mut self, state: [f64; 2]) -> [f32; 2] {
        self.state = state;
        self.obs = state.map(|v| v as f32);
        self.elapsed = 0;
        self.needs_reset = false;
        self.obs
    }

    /// Gymnasium's reset as an array; see [`Env::reset`].
    #[inline]
    pub fn reset_array(&mut self, seed: Option<u64>) -> [f32; 2] {
        if let Some(seed) = seed {
            self.rng = StdRng::seed_from_u64(seed);
        }
        let position = uniform(&mut self.rng, RESET_LOW, RESET_HIGH);
        self.reset_to([position, 0.0])
    }

    /// The internal float64 state `[position, velocity]`.
    #[inline]
    pub fn state(&self) -> [f64; 2] {
        self.state
    }

    /// The current observation (the state cast to f32).
    #[inline]
    pub fn observation(&self) -> [f32; 2] {
        self.obs
    }

    /// Steps taken since the last reset.
    #[inline]
    pub fn elapsed_steps(&self) -> u32 {
        self.elapsed
    }

    /// True before the first reset and after `terminated` or `truncated`.
    #[inline]
    pub fn needs_reset(&self) -> bool {
        self.needs_reset
    }

    /// One step with action 0 (accelerate left), 1 (don't) or 2 (right). Returns
    /// `(obs, reward, terminated, truncated)` ([`MountainCarStep`]); reward is -1.0 on every
    /// step; `truncated` is true at elapsed step 200 (also when `terminated` is). Errors:
    /// [`EnvError::InvalidAction`] for any other action, [`EnvError::NeedsReset`] after the
    /// episode ended.
    #[inline]
    pub fn step_discrete(&mut self, action: i64) -> Result<MountainCarStep, EnvError> {
        if self.needs_reset {
            return Err(needs_reset(Self::ID));
        }
        if action as u64 > 2 {
            return Err(invalid_action(
                Self::ID,
                action.to_string(),
                &SPEC.action_space,
            ));
        }
        Ok(self.step_unchecked(action))
    }

    /// [`Self::step_discrete`] without checks (`action < 3`, live episode).
    #[inline(always)]
    pub(crate) fn step_unchecked(&mut self, action: i64) -> MountainCarStep {
        let s = dynamics(self.state, action);
        self.state = s;
        self.obs = s.map(|v| v as f32);
        self.elapsed += 1;
        let terminated = s[0] >= GOAL_POSITION && s[1] >= GOAL_VELOCITY;
        let truncated = self.elapsed >= MAX_EPISODE_STEPS;
        self.needs_reset = terminated | truncated;
        (self.obs, -1.0, terminated, truncated)
    }
}

impl Env for MountainCar {
    fn spec(&self) -> &EnvSpec {
        &SPEC
    }

    fn reset(&mut self, seed: Option<u64>) -> &[f32] {
        self.reset_array(seed);
        &self.obs
    }

    fn step(&mut self, action: Action<'_>) -> Result<StepResult<'_>, EnvError> {
        let (_, reward, terminated, truncated) = match action {
            Action::Discrete(a) => self.step_discrete(a)?,
            Action::Continuous(_) => {
                return Err(invalid_action(
                    Self::ID,
                    action.to_string(),
                    &SPEC.action_space,
                ))
            }
        };
        Ok(StepResult {
            obs: &self.obs,
            reward,
            terminated,
            truncated,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_matches_gymnasium() {
        let spec = MountainCar::spec_static();
        assert_eq!(spec.action_space, Space::Discrete { n: 3 });
        assert_eq!(
            spec.observation_space,
            Space::Box {
                low: vec![-1.2, -0.07],
                high: vec![0.6, 0.07]
            }
        );
        assert_eq!(
            (spec.max_episode_steps, spec.reward_threshold),
            (200, -110.0)
        );
    }

    #[test]
    fn left_wall_stops_the_car_and_goal_terminates() {
        let mut env = MountainCar::new();
        env.reset_to([-1.19, -0.05]);
        let (obs, r, term, _) = env.step_discrete(0).unwrap();
        assert_eq!(env.state(), [MIN_POSITION, 0.0]);
        assert_eq!(obs, [-1.2f32, 0.0]);
        assert!(!term && r == -1.0);
        env.reset_to([0.49, 0.05]);
        let (_, r, term, trunc) = env.step_discrete(2).unwrap();
        assert!(term && !trunc && r == -1.0 && env.needs_reset());
        // The speed is clipped.
        env.reset_to([-0.5, 0.0699]);
        env.step_discrete(2).unwrap();
        assert_eq!(env.state()[1], MAX_SPEED);
    }
}
