//! Gymnasium 1.x `MountainCarContinuous-v0`, reproduced bit for bit (the `TimeLimit(999)`
//! wrapper included).
//!
//! The state `[position, velocity]` (m, m/step) is float64 right after reset (Gymnasium's
//! reset array) and float32 after every step (Gymnasium stores
//! `np.array([position, velocity], dtype=np.float32)`). Gymnasium's `step` is a few lines of
//! scalar arithmetic whose precision numpy 2 decides operation by operation (NEP 50): a numpy
//! float32 combined with a Python float stays float32 (the Python float rounded to float32
//! first, comparisons included), anything with a numpy float64 becomes float64. So the
//! result depends on the state's precision and on the action's type ([`ActionScalar`]: a
//! float32 array, a float64 array, or a Python list), and this module replays those lines
//! with their types (the private `Num`), in Gymnasium's order:
//!
//! 1. `force = min(max(action[0], MIN_ACTION), MAX_ACTION)` (the action itself when in
//!    range, else the Python float bound);
//! 2. `velocity += force * POWER - 0.0025 * cos(3 * position)` (`cos` is the platform's;
//!    Gymnasium calls `math.cos`, a float64 of a float64 or float32 argument);
//! 3. the velocity clipped to `[-MAX_SPEED, MAX_SPEED]`, `position += velocity`, the
//!    position clipped to `[MIN_POSITION, MAX_POSITION]`, velocity 0 at the left wall when
//!    moving left;
//! 4. terminated when `position >= GOAL_POSITION` and `velocity >= GOAL_VELOCITY`;
//! 5. reward `-0.1 * action[0]**2` (glibc `pow`, the action as given, not the clipped
//!    force), plus 100 on the terminating step, in float64.
//!
//! [`Env::step`], [`MountainCarContinuous::step_continuous`] and `VecEnv::step_continuous`
//! take float32 actions of the action space `Box([-1], [1])`;
//! [`MountainCarContinuous::step_unbounded`] takes any finite action of any of the three
//! types, as Gymnasium's `step` does (the committed recordings give Python floats up to
//! +-1.5).
//!
//! Reset draws the position uniformly from `[-0.6, -0.4)` with this env's own [`StdRng`]
//! (velocity 0); seeded runs repeat exactly, but numpy's generator is not reproduced.

use std::sync::LazyLock;

use rand::rngs::StdRng;
use rand::SeedableRng;

use crate::common::{invalid_continuous, needs_reset, uniform};
use crate::env::{Env, EnvError, EnvSpec, StepResult};
use crate::numerics::pow2;
use crate::space::{Action, ActionScalar, Space};

/// Lowest action (force), `min_action`.
pub const MIN_ACTION: f64 = -1.0;
/// Highest action (force), `max_action`.
pub const MAX_ACTION: f64 = 1.0;
/// Left end of the track, m (`min_position`).
pub const MIN_POSITION: f64 = -1.2;
/// Right end of the track, m (`max_position`).
pub const MAX_POSITION: f64 = 0.6;
/// Bound of the speed, m per step (`max_speed`).
pub const MAX_SPEED: f64 = 0.07;
/// Position of the flag, m (`goal_position`; 0.45 here, 0.5 in `MountainCar-v0`).
pub const GOAL_POSITION: f64 = 0.45;
/// Minimum velocity at the flag to terminate (`goal_velocity`, the default 0).
pub const GOAL_VELOCITY: f64 = 0.0;
/// Velocity change per unit of force, per step (`power`).
pub const POWER: f64 = 0.0015;
/// Gravity's factor on `cos(3 * position)`, per step (a literal in Gymnasium's `step`).
pub const GRAVITY: f64 = 0.0025;
/// Reward on the terminating step, on top of the action cost.
pub const GOAL_REWARD: f64 = 100.0;
/// Factor of the action cost `action**2` in the reward.
pub const ACTION_COST: f64 = 0.1;
/// `TimeLimit` of `MountainCarContinuous-v0`.
pub const MAX_EPISODE_STEPS: u32 = 999;
/// Bounds of the reset position, `[RESET_LOW, RESET_HIGH)`.
pub const RESET_LOW: f64 = -0.6;
pub const RESET_HIGH: f64 = -0.4;

static SPEC: LazyLock<EnvSpec> = LazyLock::new(|| EnvSpec {
    id: MountainCarContinuous::ID,
    observation_space: Space::Box {
        low: vec![MIN_POSITION as f32, -MAX_SPEED as f32],
        high: vec![MAX_POSITION as f32, MAX_SPEED as f32],
    },
    action_space: Space::Box {
        low: vec![MIN_ACTION as f32],
        high: vec![MAX_ACTION as f32],
    },
    max_episode_steps: MAX_EPISODE_STEPS,
    reward_threshold: 90.0,
    // -0.1 * a^2 with |a| <= 1, plus 100 on the terminating step.
    reward_range: (-ACTION_COST, GOAL_REWARD),
    max_episode_return: GOAL_REWARD,
});

/// What the steps return: `(observation, reward, terminated, truncated)`.
pub type MountainCarContinuousStep = ([f32; 2], f64, bool, bool);

/// A number inside Gymnasium's `step`, typed as numpy 2 types it: a numpy float32, a numpy
/// float64, or a Python float (or int). Operations follow NEP 50's promotion: float32 with
/// float32 or with a Python number stays float32 (the Python number rounded to float32
/// first, in comparisons too); anything with a numpy float64, or float32 with float64, is
/// float64; Python with Python is float64 (a Python float).
#[derive(Clone, Copy, Debug)]
enum Num {
    F32(f32),
    F64(f64),
    Py(f64),
}

impl Num {
    #[inline(always)]
    fn value(self) -> f64 {
        match self {
            Num::F32(v) => v as f64,
            Num::F64(v) | Num::Py(v) => v,
        }
    }

    #[inline(always)]
    fn binary(
        self,
        rhs: Num,
        op32: impl Fn(f32, f32) -> f32,
        op64: impl Fn(f64, f64) -> f64,
    ) -> Num {
        match (self, rhs) {
            (Num::F32(a), Num::F32(b)) => Num::F32(op32(a, b)),
            (Num::F32(a), Num::Py(b)) => Num::F32(op32(a, b as f32)),
            (Num::Py(a), Num::F32(b)) => Num::F32(op32(a as f32, b)),
            (Num::Py(a), Num::Py(b)) => Num::Py(op64(a, b)),
            (a, b) => Num::F64(op64(a.value(), b.value())),
        }
    }

    #[inline(always)]
    fn compare(
        self,
        rhs: Num,
        op32: impl Fn(f32, f32) -> bool,
        op64: impl Fn(f64, f64) -> bool,
    ) -> bool {
        match (self, rhs) {
            (Num::F32(a), Num::F32(b)) => op32(a, b),
            (Num::F32(a), Num::Py(b)) => op32(a, b as f32),
            (Num::Py(a), Num::F32(b)) => op32(a as f32, b),
            (a, b) => op64(a.value(), b.value()),
        }
    }

    #[inline(always)]
    fn add(self, rhs: Num) -> Num {
        self.binary(rhs, |a, b| a + b, |a, b| a + b)
    }
    #[inline(always)]
    fn sub(self, rhs: Num) -> Num {
        self.binary(rhs, |a, b| a - b, |a, b| a - b)
    }
    #[inline(always)]
    fn mul(self, rhs: Num) -> Num {
        self.binary(rhs, |a, b| a * b, |a, b| a * b)
    }
    #[inline(always)]
    fn gt(self, rhs: Num) -> bool {
        self.compare(rhs, |a, b| a > b, |a, b| a > b)
    }
    #[inline(always)]
    fn lt(self, rhs: Num) -> bool {
        self.compare(rhs, |a, b| a < b, |a, b| a < b)
    }
    #[inline(always)]
    fn ge(self, rhs: Num) -> bool {
        self.compare(rhs, |a, b| a >= b, |a, b| a >= b)
    }
    #[inline(always)]
    fn eq(self, rhs: Num) -> bool {
        self.compare(rhs, |a, b| a == b, |a, b| a == b)
    }
}

impl From<ActionScalar> for Num {
    #[inline(always)]
    fn from(a: ActionScalar) -> Num {
        match a {
            ActionScalar::F32(v) => Num::F32(v),
            ActionScalar::F64(v) => Num::F64(v),
            ActionScalar::PyFloat(v) => Num::Py(v),
        }
    }
}

/// Gymnasium's `step` arithmetic, line by line, from `[position, velocity]` (numpy float32
/// or float64 scalars) and `action[0]`; returns the new float32 state and `terminated`.
#[inline(always)]
fn dynamics([position, velocity]: [Num; 2], action: Num) -> ([f32; 2], bool) {
    use Num::Py;
    // force = min(max(action[0], self.min_action), self.max_action): Python's max(a, b)
    // keeps a unless b > a, min(a, b) keeps a unless b < a.
    let force = if Py(MIN_ACTION).gt(action) {
        Py(MIN_ACTION)
    } else {
        action
    };
    let force = if Py(MAX_ACTION).lt(force) {
        Py(MAX_ACTION)
    } else {
        force
    };
    // velocity += force * self.power - 0.0025 * math.cos(3 * position)
    let cos_term = Py(GRAVITY * Py(3.0).mul(position).value().cos());
    let mut velocity = velocity.add(force.mul(Py(POWER)).sub(cos_term));
    if velocity.gt(Py(MAX_SPEED)) {
        velocity = Py(MAX_SPEED);
    }
    if velocity.lt(Py(-MAX_SPEED)) {
        velocity = Py(-MAX_SPEED);
    }
    let mut position = position.add(velocity);
    if position.gt(Py(MAX_POSITION)) {
        position = Py(MAX_POSITION);
    }
    if position.lt(Py(MIN_POSITION)) {
        position = Py(MIN_POSITION);
    }
    if position.eq(Py(MIN_POSITION)) && velocity.lt(Py(0.0)) {
        velocity = Py(0.0);
    }
    let terminated = position.ge(Py(GOAL_POSITION)) && velocity.ge(Py(GOAL_VELOCITY));
    // self.state = np.array([position, velocity], dtype=np.float32)
    (
        [position.value() as f32, velocity.value() as f32],
        terminated,
    )
}

/// `MountainCarContinuous-v0` with its `TimeLimit`. Starts un-reset: call [`Env::reset`]
/// (or [`MountainCarContinuous::reset_to`]) before stepping, otherwise the steps give
/// [`EnvError::NeedsReset`].
#[derive(Clone, Debug)]
pub struct MountainCarContinuous {
    /// `[position, velocity]`; float32 values when `state_is_f32`.
    state: [f64; 2],
    /// False right after reset (Gymnasium's float64 reset array), true after a step.
    state_is_f32: bool,
    obs: [f32; 2],
    elapsed: u32,
    needs_reset: bool,
    rng: StdRng,
}

impl Default for MountainCarContinuous {
    fn default() -> Self {
        Self::new()
    }
}

impl MountainCarContinuous {
    pub const ID: &'static str = "MountainCarContinuous-v0";

    /// A new, un-reset env whose generator is seeded from OS entropy; `reset(Some(seed))`
    /// reseeds it.
    pub fn new() -> Self {
        MountainCarContinuous {
            state: [0.0; 2],
            state_is_f32: false,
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

    /// Puts the env in the reset state `state` (`[position, velocity]`, float64 as
    /// Gymnasium's reset stores it) with 0 elapsed steps (the rng is untouched); returns the
    /// observation. For tests and golden replays.
    pub fn reset_to(&mut self, state: [f64; 2]) -> [f32; 2] {
        self.state = state;
        self.state_is_f32 = false;
        self.start_episode()
    }

    /// Puts the env in the float32 state `state`, as Gymnasium holds it after a step, with 0
    /// elapsed steps; returns the observation. The next step computes in float32, as
    /// Gymnasium's would from that state.
    pub fn set_state(&mut self, state: [f32; 2]) -> [f32; 2] {
        self.state = state.map(f64::from);
        self.state_is_f32 = true;
        self.start_episode()
    }

    fn start_episode(&mut self) -> [f32; 2] {
        self.obs = self.state.map(|v| v as f32);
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

    /// The internal state `[position, velocity]` as float64 (float32 values after a step).
    #[inline]
    pub fn state(&self) -> [f64; 2] {
        self.state
    }

    /// Whether the state is float32 (after a step) rather than float64 (right after reset).
    #[inline]
    pub fn state_is_f32(&self) -> bool {
        self.state_is_f32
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

    /// One step with the force `action` in `[-1, 1]`. Returns
    /// `(obs, reward, terminated, truncated)` ([`MountainCarContinuousStep`]); reward is
    /// `-0.1 * action**2`, plus 100 on the terminating step; `truncated` is true at elapsed
    /// step 999 (also when `terminated` is). Errors: [`EnvError::InvalidAction`] for an
    /// action outside `[-1, 1]` or NaN, [`EnvError::NeedsReset`] after the episode ended.
    #[inline]
    pub fn step_continuous(&mut self, action: f32) -> Result<MountainCarContinuousStep, EnvError> {
        if self.needs_reset {
            return Err(needs_reset(Self::ID));
        }
        if !in_space(action) {
            return Err(invalid_continuous(Self::ID, &[action], &SPEC.action_space));
        }
        Ok(self.step_unchecked(action))
    }

    /// Gymnasium's `step` for any finite `action`, typed as Gymnasium received it (see
    /// [`ActionScalar`]): the force is the action clipped to `[-1, 1]`, the reward's cost uses
    /// the action as given (`-0.1 * action**2`). Errors: [`EnvError::InvalidAction`] for a
    /// NaN or infinite action, [`EnvError::NeedsReset`] after the episode ended.
    pub fn step_unbounded(
        &mut self,
        action: ActionScalar,
    ) -> Result<MountainCarContinuousStep, EnvError> {
        if self.needs_reset {
            return Err(needs_reset(Self::ID));
        }
        if !action.value().is_finite() {
            return Err(invalid_continuous(
                Self::ID,
                &[action.value() as f32],
                &SPEC.action_space,
            ));
        }
        Ok(self.step_typed(action.into()))
    }

    /// One step with a float32 action without checks (finite action, live episode).
    #[inline(always)]
    pub(crate) fn step_unchecked(&mut self, action: f32) -> MountainCarContinuousStep {
        self.step_typed(Num::F32(action))
    }

    #[inline(always)]
    fn step_typed(&mut self, action: Num) -> MountainCarContinuousStep {
        let [p, v] = self.state;
        let state = if self.state_is_f32 {
            [Num::F32(p as f32), Num::F32(v as f32)]
        } else {
            [Num::F64(p), Num::F64(v)]
        };
        let (obs, terminated) = dynamics(state, action);
        self.state = obs.map(f64::from);
        self.state_is_f32 = true;
        self.obs = obs;
        // reward = 0 (100.0 when terminated); reward -= math.pow(action[0], 2) * 0.1
        let base = if terminated { GOAL_REWARD } else { 0.0 };
        let reward = base - pow2(action.value()) * ACTION_COST;
        self.elapsed += 1;
        let truncated = self.elapsed >= MAX_EPISODE_STEPS;
        self.needs_reset = terminated | truncated;
        (obs, reward, terminated, truncated)
    }
}

/// Whether `a` is in `[-1, 1]` (false for NaN).
#[inline(always)]
pub(crate) fn in_space(a: f32) -> bool {
    (MIN_ACTION as f32) <= a && a <= MAX_ACTION as f32
}

impl Env for MountainCarContinuous {
    fn spec(&self) -> &EnvSpec {
        &SPEC
    }

    fn reset(&mut self, seed: Option<u64>) -> &[f32] {
        self.reset_array(seed);
        &self.obs
    }

    fn step(&mut self, action: Action<'_>) -> Result<StepResult<'_>, EnvError> {
        let a = match action {
            Action::Continuous(&[a]) => a,
            Action::Continuous(a) => {
                return Err(invalid_continuous(Self::ID, a, &SPEC.action_space))
            }
            Action::Discrete(_) => {
                return Err(crate::common::invalid_action(
                    Self::ID,
                    action.to_string(),
                    &SPEC.action_space,
                ))
            }
        };
        let (_, reward, terminated, truncated) = self.step_continuous(a)?;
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
        let spec = MountainCarContinuous::spec_static();
        assert_eq!(
            spec.action_space,
            Space::Box {
                low: vec![-1.0],
                high: vec![1.0]
            }
        );
        assert_eq!(
            spec.observation_space,
            Space::Box {
                low: vec![-1.2, -0.07],
                high: vec![0.6, 0.07]
            }
        );
        assert_eq!((spec.max_episode_steps, spec.reward_threshold), (999, 90.0));
    }

    #[test]
    fn state_becomes_float32_after_a_step() {
        let mut env = MountainCarContinuous::new();
        env.reset_to([-0.5, 0.0]);
        assert!(!env.state_is_f32());
        env.step_continuous(0.5).unwrap();
        assert!(env.state_is_f32());
        assert_eq!(env.state().map(|v| v as f32 as f64), env.state());
    }

    #[test]
    fn goal_reward_and_action_cost() {
        let mut env = MountainCarContinuous::new();
        env.reset_to([0.44, 0.05]);
        let (_, r, term, trunc) = env.step_continuous(1.0).unwrap();
        assert!(term && !trunc);
        assert_eq!(r, 100.0 - 0.1);
        env.reset_to([-0.5, 0.0]);
        let (_, r, term, _) = env.step_continuous(-0.5).unwrap();
        assert!(!term);
        assert_eq!(r, 0.0 - 0.25 * 0.1);
        // Zero action: reward exactly +0.0 (Python's 0 - 0.0).
        let (_, r, ..) = env.step_continuous(0.0).unwrap();
        assert_eq!(r.to_bits(), 0.0f64.to_bits());
    }

    #[test]
    fn unbounded_action_clips_the_force_but_not_the_cost() {
        let (mut a, mut b) = (MountainCarContinuous::new(), MountainCarContinuous::new());
        for s in [[-0.5, 0.0], [-0.3, 0.01]] {
            a.reset_to(s);
            b.reset_to(s);
            let (oa, ra, ..) = a.step_unbounded(ActionScalar::F32(1.5)).unwrap();
            let (ob, rb, ..) = b.step_continuous(1.0).unwrap();
            // The clipped force is the Python float 1.0 rather than a float32 (Gymnasium's
            // min/max return the bound), which can round differently; the cost is 0.225
            // against 0.1.
            assert!((oa[1] - ob[1]).abs() < 1e-6);
            assert_eq!((ra, rb), (-0.225, -0.1));
        }
        assert!(a.step_continuous(1.5).is_err());
        assert!(a.step_unbounded(ActionScalar::F32(f32::INFINITY)).is_err());
        assert!(a.step_unbounded(ActionScalar::PyFloat(f64::NAN)).is_err());
        assert_eq!(a.elapsed_steps(), 1);
    }
}
