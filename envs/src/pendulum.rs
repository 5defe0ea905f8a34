//! Gymnasium 1.x `Pendulum-v1`, reproduced bit for bit (the `TimeLimit(200)` wrapper
//! included).
//!
//! The state `[th, thdot]` (rad, rad/s; `th = 0` is upright) is `f64`. The torque `u` (N m)
//! is a float32 for [`Env::step`], [`Pendulum::step_continuous`] and `VecEnv` (the Box's
//! dtype); [`Pendulum::step_unbounded`] also takes the float64 (or Python float) torques the
//! committed recordings used, which numpy computes in float64. One step, in Gymnasium's order
//! and with numpy 2's types (a float32 combined with a Python float stays float32):
//!
//! 1. `u = clip(u, -MAX_TORQUE, MAX_TORQUE)` (float32);
//! 2. `costs = angle_normalize(th)**2 + 0.1 * thdot**2 + 0.001 * u**2`, where
//!    [`angle_normalize`] is `((x + pi) % (2 pi)) - pi` with Python's floored `%`, `**2` of
//!    a float64 is glibc's `pow(x, 2)` and, for a float32 torque, `0.001 * u**2` is float32
//!    (`powf(u, 2)`, then the product with 0.001 rounded to float32), added last in float64;
//! 3. `newthdot = thdot + (3 g / (2 l) * sin(th) + 3 / (m l^2) * u) * DT`, the torque term
//!    `3.0 * u` in the torque's precision, then clipped to `[-MAX_SPEED, MAX_SPEED]`;
//! 4. `newth = th + newthdot * DT` (not wrapped);
//! 5. reward `-costs` (float64; computed from the state before the step).
//!
//! The observation is `[cos th, sin th, thdot]` cast to `f32`; `sin`/`cos` are the
//! platform's (numpy 2.x calls libm for float64). Pendulum never terminates; episodes end by
//! the time limit.
//!
//! Gymnasium registers no `reward_threshold` for `Pendulum-v1`: the spec's -200 is
//! proxima's choice (a policy that swings up and holds typically scores -150 to -200).
//!
//! Reset draws `th` uniformly from `[-pi, pi)` and `thdot` from `[-1, 1)` with this env's
//! own [`StdRng`]; seeded runs repeat exactly, but numpy's generator is not reproduced.

use std::f64::consts::PI;
use std::sync::LazyLock;

use rand::rngs::StdRng;
use rand::SeedableRng;

use crate::common::{invalid_action, invalid_continuous, needs_reset, uniform};
use crate::env::{Env, EnvError, EnvSpec, StepResult};
use crate::numerics::{pow2, pow2_f32, py_mod};
use crate::space::{Action, ActionScalar, Space};

/// Bound of `thdot`, rad/s (`max_speed`).
pub const MAX_SPEED: f64 = 8.0;
/// Bound of the torque, N m (`max_torque`).
pub const MAX_TORQUE: f64 = 2.0;
/// Time step, s (`dt`).
pub const DT: f64 = 0.05;
/// Gravity, m/s^2 (`g`, the default of `gymnasium.make("Pendulum-v1")`).
pub const G: f64 = 10.0;
/// Mass, kg (`m`).
pub const M: f64 = 1.0;
/// Length, m (`l`).
pub const L: f64 = 1.0;
/// `TimeLimit` of `Pendulum-v1`.
pub const MAX_EPISODE_STEPS: u32 = 200;
/// Reset bounds (`DEFAULT_X`, `DEFAULT_Y`): `th` in `[-DEFAULT_X, DEFAULT_X)`, `thdot` in
/// `[-DEFAULT_Y, DEFAULT_Y)`.
pub const DEFAULT_X: f64 = PI;
pub const DEFAULT_Y: f64 = 1.0;
/// proxima's solved threshold (Gymnasium has none for `Pendulum-v1`).
pub const REWARD_THRESHOLD: f64 = -200.0;

/// The largest cost one step can have (angle pi, speed 8, torque 2), computed as the step
/// computes it; every reward is at least its negative.
pub fn max_cost() -> f64 {
    pow2(PI) + 0.1 * pow2(MAX_SPEED) + (0.001 * pow2_f32(MAX_TORQUE as f32)) as f64
}

static SPEC: LazyLock<EnvSpec> = LazyLock::new(|| EnvSpec {
    id: Pendulum::ID,
    observation_space: Space::Box {
        low: vec![-1.0, -1.0, -MAX_SPEED as f32],
        high: vec![1.0, 1.0, MAX_SPEED as f32],
    },
    action_space: Space::Box {
        low: vec![-MAX_TORQUE as f32],
        high: vec![MAX_TORQUE as f32],
    },
    max_episode_steps: MAX_EPISODE_STEPS,
    reward_threshold: REWARD_THRESHOLD,
    reward_range: (-max_cost(), 0.0),
    max_episode_return: 0.0,
});

/// What the steps return: `(observation, reward, terminated, truncated)`; `terminated` is
/// always false.
pub type PendulumStep = ([f32; 3], f64, bool, bool);

/// Gymnasium's `angle_normalize(x) = ((x + pi) % (2 * pi)) - pi`, with Python's floored
/// modulo: the result is in `[-pi, pi]`.
#[inline(always)]
pub fn angle_normalize(x: f64) -> f64 {
    py_mod(x + PI, 2.0 * PI) - PI
}

/// numpy's `np.clip` of a float32 (NaN stays NaN).
#[inline(always)]
fn clip_f32(x: f32, lo: f32, hi: f32) -> f32 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

/// The torque after `np.clip(u, -max_torque, max_torque)[0]`: a float32 for a float32
/// array; a float64 for a float64 array or a list (numpy makes a float64 array of it).
#[derive(Clone, Copy)]
enum Torque {
    F32(f32),
    F64(f64),
}

/// One step of Gymnasium's dynamics: `(new state, costs)`.
#[inline(always)]
fn dynamics([th, thdot]: [f64; 2], u: Torque) -> ([f64; 2], f64) {
    let (g, m, l, dt) = (G, M, L, DT);
    // `0.001 * (u**2)` and `3.0 / (m * l**2) * u` (`l**2` is a Python float, 1.0) in the
    // torque's precision; a float32 result joins the float64 sums exactly widened.
    let (torque_cost, torque_term) = match u {
        Torque::F32(u) => {
            let u = clip_f32(u, -MAX_TORQUE as f32, MAX_TORQUE as f32);
            let cost = 0.001 * pow2_f32(u);
            let term = (3.0 / (m * (l * l))) as f32 * u;
            (cost as f64, term as f64)
        }
        Torque::F64(u) => {
            let u = crate::mountain_car::clip(u, -MAX_TORQUE, MAX_TORQUE);
            (0.001 * pow2(u), 3.0 / (m * (l * l)) * u)
        }
    };
    let costs = pow2(angle_normalize(th)) + 0.1 * pow2(thdot) + torque_cost;
    let newthdot = thdot + (3.0 * g / (2.0 * l) * th.sin() + torque_term) * dt;
    let newthdot = crate::mountain_car::clip(newthdot, -MAX_SPEED, MAX_SPEED);
    let newth = th + newthdot * dt;
    ([newth, newthdot], costs)
}

#[inline(always)]
fn observation([th, thdot]: [f64; 2]) -> [f32; 3] {
    [th.cos() as f32, th.sin() as f32, thdot as f32]
}

/// `Pendulum-v1` with its `TimeLimit`. Starts un-reset: call [`Env::reset`] (or
/// [`Pendulum::reset_to`]) before stepping, otherwise the steps give
/// [`EnvError::NeedsReset`].
#[derive(Clone, Debug)]
pub struct Pendulum {
    /// `[th, thdot]`.
    state: [f64; 2],
    obs: [f32; 3],
    elapsed: u32,
    needs_reset: bool,
    rng: StdRng,
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

impl Pendulum {
    pub const ID: &'static str = "Pendulum-v1";

    /// A new, un-reset env whose generator is seeded from OS entropy; `reset(Some(seed))`
    /// reseeds it.
    pub fn new() -> Self {
        Pendulum {
            state: [0.0; 2],
            obs: [0.0; 3],
            elapsed: 0,
            needs_reset: true,
            rng: StdRng::from_os_rng(),
        }
    }

    /// The spec (also available through [`Env::spec`]).
    pub fn spec_static() -> &'static EnvSpec {
        &SPEC
    }

    /// Puts the env in `state` (`[th, thdot]`) with 0 elapsed steps (the rng is untouched);
    /// returns the observation. For tests and golden replays.
    pub fn reset_to(&mut self, state: [f64; 2]) -> [f32; 3] {
        self.state = state;
        self.obs = observation(state);
        self.elapsed = 0;
        self.needs_reset = false;
        self.obs
    }

    /// Gymnasium's reset as an array; see [`Env::reset`].
    #[inline]
    pub fn reset_array(&mut self, seed: Option<u64>) -> [f32; 3] {
        if let Some(seed) = seed {
            self.rng = StdRng::seed_from_u64(seed);
        }
        let th = uniform(&mut self.rng, -DEFAULT_X, DEFAULT_X);
        let thdot = uniform(&mut self.rng, -DEFAULT_Y, DEFAULT_Y);
        self.reset_to([th, thdot])
    }

    /// The internal float64 state `[th, thdot]`.
    #[inline]
    pub fn state(&self) -> [f64; 2] {
        self.state
    }

    /// The current observation.
    #[inline]
    pub fn observation(&self) -> [f32; 3] {
        self.obs
    }

    /// Steps taken since the last reset.
    #[inline]
    pub fn elapsed_steps(&self) -> u32 {
        self.elapsed
    }

    /// True before the first reset and after the time limit.
    #[inline]
    pub fn needs_reset(&self) -> bool {
        self.needs_reset
    }

    /// One step with torque `u` in `[-2, 2]`. Returns `(obs, reward, terminated, truncated)`
    /// ([`PendulumStep`]); reward is `-(angle_normalize(th)**2 + 0.1 thdot**2 + 0.001 u**2)`
    /// of the state before the step; `truncated` is true at elapsed step 200. Errors:
    /// [`EnvError::InvalidAction`] for a torque outside `[-2, 2]` or NaN,
    /// [`EnvError::NeedsReset`] after the episode ended.
    #[inline]
    pub fn step_continuous(&mut self, u: f32) -> Result<PendulumStep, EnvError> {
        if self.needs_reset {
            return Err(needs_reset(Self::ID));
        }
        if !in_space(u) {
            return Err(invalid_continuous(Self::ID, &[u], &SPEC.action_space));
        }
        Ok(self.step_unchecked(u))
    }

    /// Gymnasium's `step` for any finite torque, typed as Gymnasium received it (see
    /// [`ActionScalar`]; a Python float behaves as a float64, since `np.clip` makes a float64
    /// array of a list): clipped to `[-2, 2]` (the reward uses the clipped torque). Errors:
    /// [`EnvError::InvalidAction`] for a NaN or infinite torque, [`EnvError::NeedsReset`]
    /// after the episode ended.
    pub fn step_unbounded(&mut self, u: ActionScalar) -> Result<PendulumStep, EnvError> {
        if self.needs_reset {
            return Err(needs_reset(Self::ID));
        }
        if !u.value().is_finite() {
            return Err(invalid_continuous(
                Self::ID,
                &[u.value() as f32],
                &SPEC.action_space,
            ));
        }
        let torque = match u {
            ActionScalar::F32(v) => Torque::F32(v),
            ActionScalar::F64(v) | ActionScalar::PyFloat(v) => Torque::F64(v),
        };
        Ok(self.step_typed(torque))
    }

    /// One step with a float32 torque without checks (finite torque, live episode).
    #[inline(always)]
    pub(crate) fn step_unchecked(&mut self, u: f32) -> PendulumStep {
        self.step_typed(Torque::F32(u))
    }

    #[inline(always)]
    fn step_typed(&mut self, u: Torque) -> PendulumStep {
        let (s, costs) = dynamics(self.state, u);
        self.state = s;
        self.obs = observation(s);
        self.elapsed += 1;
        let truncated = self.elapsed >= MAX_EPISODE_STEPS;
        self.needs_reset = truncated;
        (self.obs, -costs, false, truncated)
    }
}

/// Whether `u` is in `[-2, 2]` (false for NaN).
#[inline(always)]
pub(crate) fn in_space(u: f32) -> bool {
    -(MAX_TORQUE as f32) <= u && u <= MAX_TORQUE as f32
}

impl Env for Pendulum {
    fn spec(&self) -> &EnvSpec {
        &SPEC
    }

    fn reset(&mut self, seed: Option<u64>) -> &[f32] {
        self.reset_array(seed);
        &self.obs
    }

    fn step(&mut self, action: Action<'_>) -> Result<StepResult<'_>, EnvError> {
        let u = match action {
            Action::Continuous(&[u]) => u,
            Action::Continuous(a) => {
                return Err(invalid_continuous(Self::ID, a, &SPEC.action_space))
            }
            Action::Discrete(_) => {
                return Err(invalid_action(
                    Self::ID,
                    action.to_string(),
                    &SPEC.action_space,
                ))
            }
        };
        let (_, reward, terminated, truncated) = self.step_continuous(u)?;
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
        let spec = Pendulum::spec_static();
        assert_eq!(
            spec.action_space,
            Space::Box {
                low: vec![-2.0],
                high: vec![2.0]
            }
        );
        assert_eq!(
            spec.observation_space,
            Space::Box {
                low: vec![-1.0, -1.0, -8.0],
                high: vec![1.0, 1.0, 8.0]
            }
        );
        assert_eq!(
            (spec.max_episode_steps, spec.reward_threshold),
            (200, -200.0)
        );
        // Gymnasium's documented minimum reward, -16.2736044.
        assert!((max_cost() - 16.2736044).abs() < 1e-7);
    }

    #[test]
    fn angle_normalize_is_floored() {
        // Python: ((x + math.pi) % (2 * math.pi)) - math.pi
        assert_eq!(angle_normalize(0.0), 0.0);
        assert_eq!(angle_normalize(-4.0), 2.2831853071795862);
        assert_eq!(angle_normalize(4.0), -2.2831853071795862);
        assert_eq!(angle_normalize(7.0), 0.7168146928204138);
        assert_eq!(angle_normalize(-PI), -PI);
        assert_eq!(angle_normalize(PI), -PI);
    }

    #[test]
    fn upright_at_rest_costs_nothing_and_never_terminates() {
        let mut env = Pendulum::new();
        env.reset_to([0.0, 0.0]);
        for t in 1..=MAX_EPISODE_STEPS {
            let (obs, r, term, trunc) = env.step_continuous(0.0).unwrap();
            assert_eq!((obs, r, term), ([1.0, 0.0, 0.0], -0.0, false));
            assert_eq!(trunc, t == MAX_EPISODE_STEPS);
        }
        assert!(env.needs_reset());
    }

    #[test]
    fn speed_is_clipped_and_unbounded_torque_too() {
        let mut env = Pendulum::new();
        env.reset_to([1.0, 7.99]);
        env.step_continuous(2.0).unwrap();
        assert_eq!(env.state()[1], MAX_SPEED);
        let (mut a, mut b) = (Pendulum::new(), Pendulum::new());
        a.reset_to([0.3, -0.2]);
        b.reset_to([0.3, -0.2]);
        assert_eq!(
            a.step_unbounded(ActionScalar::F32(5.0)).unwrap(),
            b.step_continuous(2.0).unwrap()
        );
        assert!(
            a.step_continuous(2.5).is_err()
                && a.step_unbounded(ActionScalar::F64(f64::NAN)).is_err()
        );
    }
}
