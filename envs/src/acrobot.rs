//! Gymnasium 1.x `Acrobot-v1`, reproduced bit for bit (the `TimeLimit(500)` wrapper
//! included).
//!
//! The internal state `[theta1, theta2, dtheta1, dtheta2]` (rad, rad/s) is `f64`, except
//! right after reset: Gymnasium stores the reset draw as float32 (`astype(np.float32)`), so
//! [`Acrobot::reset_to`] takes `[f32; 4]`. One step is Gymnasium's, operation for
//! operation: the torque from [`AVAIL_TORQUE`] appended to the state, one [`rk4`] step of
//! [`DT`] seconds through [`dsdt`] (the "book" dynamics, Gymnasium's default), then [`wrap`]
//! of both angles into `[-pi, pi]` and [`bound`] of the velocities by [`MAX_VEL_1`] and
//! [`MAX_VEL_2`]. Reward is -1 per step and 0 on the terminating step (the free end above the
//! bar: `-cos(theta1) - cos(theta2 + theta1) > 1`). The observation is
//! `[cos theta1, sin theta1, cos theta2, sin theta2, dtheta1, dtheta2]` cast to `f32`.
//!
//! Where the plain Rust expression would round differently from numpy it is spelled out
//! (see [`crate::numerics`]): `x**2` of a numpy float64 is glibc's `pow(x, 2)`, which is
//! not always `x * x`; the first observation after a reset is numpy's float32 `cos`/`sin` of
//! the float32 state, which is numpy's own SIMD approximation. Float64 `sin`/`cos` are the
//! platform's (numpy 2.x calls libm for them too). `tests/golden_acrobot.rs` checks all this
//! against recorded episodes.
//!
//! The torque noise is Gymnasium's default, [`TORQUE_NOISE_MAX`] = 0 (no noise is drawn).
//! Reset draws each state component uniformly from `[-0.1, 0.1)` with this env's own
//! [`StdRng`] (then rounds it to `f32`, as Gymnasium does); seeded runs repeat exactly, but
//! numpy's generator is not reproduced.

use std::f64::consts::PI;
use std::sync::LazyLock;

use rand::rngs::StdRng;
use rand::SeedableRng;

use crate::common::{invalid_action, needs_reset, uniform};
use crate::env::{Env, EnvError, EnvSpec, StepResult};
use crate::numerics::{numpy_cos_f32, numpy_sin_f32, pow2};
use crate::space::{Action, Space};

/// Integration time step, seconds (`dt`).
pub const DT: f64 = 0.2;
/// Length of link 1, m.
pub const LINK_LENGTH_1: f64 = 1.0;
/// Length of link 2, m.
pub const LINK_LENGTH_2: f64 = 1.0;
/// Mass of link 1, kg.
pub const LINK_MASS_1: f64 = 1.0;
/// Mass of link 2, kg.
pub const LINK_MASS_2: f64 = 1.0;
/// Position of the centre of mass of link 1, m from its joint.
pub const LINK_COM_POS_1: f64 = 0.5;
/// Position of the centre of mass of link 2, m from its joint.
pub const LINK_COM_POS_2: f64 = 0.5;
/// Moment of inertia of either link, kg m^2.
pub const LINK_MOI: f64 = 1.0;
/// Gravity, m/s^2 (`g` inside `_dsdt`).
pub const G: f64 = 9.8;
/// Bound of `dtheta1`, rad/s (`4 * pi`).
pub const MAX_VEL_1: f64 = 4.0 * PI;
/// Bound of `dtheta2`, rad/s (`9 * pi`).
pub const MAX_VEL_2: f64 = 9.0 * PI;
/// Torque on the joint between the links for actions 0, 1, 2, N m.
pub const AVAIL_TORQUE: [f64; 3] = [-1.0, 0.0, 1.0];
/// Gymnasium's default: no noise on the torque (the only value this env supports).
pub const TORQUE_NOISE_MAX: f64 = 0.0;
/// `TimeLimit` of `Acrobot-v1`.
pub const MAX_EPISODE_STEPS: u32 = 500;
/// Bounds of the reset distribution (each state component), `[RESET_LOW, RESET_HIGH)`,
/// before the rounding to `f32`.
pub const RESET_LOW: f64 = -0.1;
pub const RESET_HIGH: f64 = 0.1;

static SPEC: LazyLock<EnvSpec> = LazyLock::new(|| {
    let high = [1.0, 1.0, 1.0, 1.0, MAX_VEL_1 as f32, MAX_VEL_2 as f32];
    EnvSpec {
        id: Acrobot::ID,
        observation_space: Space::Box {
            low: high.iter().map(|h| -h).collect(),
            high: high.to_vec(),
        },
        action_space: Space::Discrete { n: 3 },
        max_episode_steps: MAX_EPISODE_STEPS,
        reward_threshold: -100.0,
        // -1 per step, 0 on the terminating one.
        reward_range: (-1.0, 0.0),
        max_episode_return: 0.0,
    }
});

/// What [`Acrobot::step_discrete`] returns: `(observation, reward, terminated, truncated)`.
pub type AcrobotStep = ([f32; 6], f64, bool, bool);

/// Gymnasium's `wrap(x, m, M)`: adds or subtracts `M - m` until `m <= x <= M` (a loop, as
/// there, not a modulo).
#[inline]
pub fn wrap(mut x: f64, m: f64, big_m: f64) -> f64 {
    let diff = big_m - m;
    while x > big_m {
        x -= diff;
    }
    while x < m {
        x += diff;
    }
    x
}

/// Gymnasium's `bound(x, m, M)`: Python's `min(max(x, m), M)` (a NaN `x` stays NaN).
#[inline]
pub fn bound(x: f64, m: f64, big_m: f64) -> f64 {
    // Python's max(a, b) keeps a unless b > a; min(a, b) keeps a unless b < a.
    let y = if m > x { m } else { x };
    if big_m < y {
        big_m
    } else {
        y
    }
}

/// Gymnasium's `_dsdt` with `book_or_nips = "book"`: the derivative of the augmented state
/// `[theta1, theta2, dtheta1, dtheta2, torque]`, i.e.
/// `[dtheta1, dtheta2, ddtheta1, ddtheta2, 0]`, each term in Gymnasium's order.
#[inline(always)]
pub fn dsdt(s_augmented: [f64; 5]) -> [f64; 5] {
    let (m1, m2) = (LINK_MASS_1, LINK_MASS_2);
    let l1 = LINK_LENGTH_1;
    let (lc1, lc2) = (LINK_COM_POS_1, LINK_COM_POS_2);
    let (i1, i2) = (LINK_MOI, LINK_MOI);
    let g = G;
    let [theta1, theta2, dtheta1, dtheta2, a] = s_augmented;
    // `lc1**2` etc. are Python floats of these constants: exact squares (0.25 and 1).
    let (lc1_2, lc2_2, l1_2) = (lc1 * lc1, lc2 * lc2, l1 * l1);
    let cos_theta2 = theta2.cos();
    let sin_theta2 = theta2.sin();
    let d1 = m1 * lc1_2 + m2 * (l1_2 + lc2_2 + 2.0 * l1 * lc2 * cos_theta2) + i1 + i2;
    let d2 = m2 * (lc2_2 + l1 * lc2 * cos_theta2) + i2;
    let phi2 = m2 * lc2 * g * (theta1 + theta2 - PI / 2.0).cos();
    let phi1 = -m2 * l1 * lc2 * pow2(dtheta2) * sin_theta2
        - 2.0 * m2 * l1 * lc2 * dtheta2 * dtheta1 * sin_theta2
        + (m1 * lc1 + m2 * l1) * g * (theta1 - PI / 2.0).cos()
        + phi2;
    let ddtheta2 = (a + d2 / d1 * phi1 - m2 * l1 * lc2 * pow2(dtheta1) * sin_theta2 - phi2)
        / (m2 * lc2_2 + i2 - pow2(d2) / d1);
    let ddtheta1 = -(d2 * ddtheta2 + phi1) / d1;
    [dtheta1, dtheta2, ddtheta1, ddtheta2, 0.0]
}

/// Gymnasium's `rk4(derivs, y0, t)`: classic fourth-order Runge-Kutta over the sample times
/// `t` (seconds), returning the state at the last time. Per interval, with
/// `dt = t[i+1] - t[i]` and `dt2 = dt / 2`: `k1 = f(y)`, `k2 = f(y + dt2*k1)`,
/// `k3 = f(y + dt2*k2)`, `k4 = f(y + dt*k3)`, `y + dt/6 * (k1 + 2*k2 + 2*k3 + k4)`, all
/// element-wise in float64 without fused operations, as numpy computes them. (Gymnasium
/// returns the first four components; the caller slices.)
#[inline(always)]
pub fn rk4<const N: usize>(
    derivs: impl Fn([f64; N]) -> [f64; N],
    y0: [f64; N],
    t: &[f64],
) -> [f64; N] {
    let axpy = |y: &[f64; N], c: f64, k: &[f64; N]| -> [f64; N] {
        std::array::from_fn(|j| y[j] + c * k[j])
    };
    let mut y = y0;
    for w in t.windows(2) {
        let this = w[0];
        let dt = w[1] - this;
        let dt2 = dt / 2.0;
        let k1 = derivs(y);
        let k2 = derivs(axpy(&y, dt2, &k1));
        let k3 = derivs(axpy(&y, dt2, &k2));
        let k4 = derivs(axpy(&y, dt, &k3));
        let sum: [f64; N] = std::array::from_fn(|j| k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        y = axpy(&y, dt / 6.0, &sum);
    }
    y
}

/// Gymnasium's `_terminal`: the free end is higher than one link length above the pivot.
#[inline(always)]
fn is_terminal(cos_theta1: f64, s: &[f64; 4]) -> bool {
    -cos_theta1 - (s[1] + s[0]).cos() > 1.0
}

/// `Acrobot-v1` with its `TimeLimit`. Starts un-reset: call [`Env::reset`] (or
/// [`Acrobot::reset_to`]) before stepping, otherwise `step` gives [`EnvError::NeedsReset`].
#[derive(Clone, Debug)]
pub struct Acrobot {
    /// `[theta1, theta2, dtheta1, dtheta2]`, rad and rad/s.
    state: [f64; 4],
    obs: [f32; 6],
    elapsed: u32,
    /// True before the first reset and after the episode ended.
    needs_reset: bool,
    rng: StdRng,
}

impl Default for Acrobot {
    fn default() -> Self {
        Self::new()
    }
}

impl Acrobot {
    pub const ID: &'static str = "Acrobot-v1";

    /// A new, un-reset env whose generator is seeded from OS entropy; `reset(Some(seed))`
    /// reseeds it.
    pub fn new() -> Self {
        Acrobot {
            state: [0.0; 4],
            obs: [0.0; 6],
            elapsed: 0,
            needs_reset: true,
            rng: StdRng::from_os_rng(),
        }
    }

    /// The spec (also available through [`Env::spec`]).
    pub fn spec_static() -> &'static EnvSpec {
        &SPEC
    }

    /// Puts the env in the reset state `state` (float32, as Gymnasium's reset stores it)
    /// with 0 elapsed steps (the rng is untouched); returns the first observation, whose
    /// `cos`/`sin` are numpy's float32 ones, as Gymnasium's `_get_ob` computes them on the
    /// float32 state. For tests and golden replays.
    pub fn reset_to(&mut self, state: [f32; 4]) -> [f32; 6] {
        self.state = state.map(f64::from);
        self.obs = [
            numpy_cos_f32(state[0]),
            numpy_sin_f32(state[0]),
            numpy_cos_f32(state[1]),
            numpy_sin_f32(state[1]),
            state[2],
            state[3],
        ];
        self.start_episode()
    }

    /// Puts the env in the float64 state `state` (as Gymnasium holds it after a step) with 0
    /// elapsed steps; returns its observation (float64 `cos`/`sin` cast to `f32`).
    pub fn set_state(&mut self, state: [f64; 4]) -> [f32; 6] {
        self.state = state;
        self.obs = observation(&state, state[0].cos());
        self.start_episode()
    }

    fn start_episode(&mut self) -> [f32; 6] {
        self.elapsed = 0;
        self.needs_reset = false;
        self.obs
    }

    /// Gymnasium's reset as an array; see [`Env::reset`].
    #[inline]
    pub fn reset_array(&mut self, seed: Option<u64>) -> [f32; 6] {
        if let Some(seed) = seed {
            self.rng = StdRng::seed_from_u64(seed);
        }
        let mut s = [0.0f32; 4];
        for v in &mut s {
            *v = uniform(&mut self.rng, RESET_LOW, RESET_HIGH) as f32;
        }
        self.reset_to(s)
    }

    /// The internal float64 state `[theta1, theta2, dtheta1, dtheta2]`.
    #[inline]
    pub fn state(&self) -> [f64; 4] {
        self.state
    }

    /// The current observation.
    #[inline]
    pub fn observation(&self) -> [f32; 6] {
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

    /// One step with action 0, 1 or 2 (torque -1, 0, +1 N m). Returns
    /// `(obs, reward, terminated, truncated)` ([`AcrobotStep`]); reward is -1.0, or 0.0 on
    /// the terminating step; `truncated` is true at elapsed step 500 (also when `terminated`
    /// is). Errors: [`EnvError::InvalidAction`] for any other action,
    /// [`EnvError::NeedsReset`] after the episode ended.
    #[inline]
    pub fn step_discrete(&mut self, action: i64) -> Result<AcrobotStep, EnvError> {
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
        Ok(self.step_unchecked(action as usize))
    }

    /// [`Self::step_discrete`] without checks (`action < 3`, live episode).
    #[inline(always)]
    pub(crate) fn step_unchecked(&mut self, action: usize) -> AcrobotStep {
        let torque = AVAIL_TORQUE[action];
        let [s0, s1, s2, s3] = self.state;
        let y = rk4(dsdt, [s0, s1, s2, s3, torque], &[0.0, DT]);
        let ns = [
            wrap(y[0], -PI, PI),
            wrap(y[1], -PI, PI),
            bound(y[2], -MAX_VEL_1, MAX_VEL_1),
            bound(y[3], -MAX_VEL_2, MAX_VEL_2),
        ];
        self.state = ns;
        let cos_theta1 = ns[0].cos();
        let terminated = is_terminal(cos_theta1, &ns);
        let reward = if !terminated { -1.0 } else { 0.0 };
        self.obs = observation(&ns, cos_theta1);
        self.elapsed += 1;
        let truncated = self.elapsed >= MAX_EPISODE_STEPS;
        self.needs_reset = terminated | truncated;
        (self.obs, reward, terminated, truncated)
    }
}

/// Gymnasium's `_get_ob` of a float64 state.
#[inline(always)]
fn observation(s: &[f64; 4], cos_theta1: f64) -> [f32; 6] {
    [
        cos_theta1 as f32,
        s[0].sin() as f32,
        s[1].cos() as f32,
        s[1].sin() as f32,
        s[2] as f32,
        s[3] as f32,
    ]
}

impl Env for Acrobot {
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
    fn constants_match_gymnasium() {
        // Python: 4 * math.pi, 9 * math.pi
        assert_eq!(MAX_VEL_1.to_bits(), 12.566370614359172f64.to_bits());
        assert_eq!(MAX_VEL_2.to_bits(), 28.274333882308138f64.to_bits());
        let spec = Acrobot::spec_static();
        assert_eq!(spec.action_space, Space::Discrete { n: 3 });
        assert_eq!(
            spec.observation_space,
            Space::Box {
                low: vec![-1.0, -1.0, -1.0, -1.0, -12.566371, -28.274334],
                high: vec![1.0, 1.0, 1.0, 1.0, 12.566371, 28.274334],
            }
        );
        assert_eq!(
            (spec.max_episode_steps, spec.reward_threshold),
            (500, -100.0)
        );
    }

    #[test]
    fn wrap_and_bound() {
        assert_eq!(wrap(3.5, -PI, PI), 3.5 - 2.0 * PI);
        assert_eq!(wrap(-7.0, -PI, PI), -7.0 + 2.0 * PI);
        assert_eq!(wrap(-10.0, -PI, PI), -10.0 + 2.0 * PI + 2.0 * PI);
        assert_eq!(wrap(PI, -PI, PI), PI);
        assert_eq!(bound(20.0, -MAX_VEL_1, MAX_VEL_1), MAX_VEL_1);
        assert_eq!(bound(-20.0, -MAX_VEL_1, MAX_VEL_1), -MAX_VEL_1);
        assert_eq!(bound(1.5, -MAX_VEL_1, MAX_VEL_1), 1.5);
        assert!(bound(f64::NAN, -1.0, 1.0).is_nan());
    }

    #[test]
    fn rk4_integrates_a_linear_system() {
        // y' = y: one RK4 step of h is 1 + h + h^2/2 + h^3/6 + h^4/24.
        let y = rk4(|y: [f64; 1]| y, [1.0], &[0.0, 0.1]);
        let h = 0.1f64;
        assert!(
            (y[0] - (1.0 + h + h * h / 2.0 + h.powi(3) / 6.0 + h.powi(4) / 24.0)).abs() < 1e-15
        );
        // Several intervals.
        let y = rk4(|y: [f64; 1]| y, [1.0], &[0.0, 0.5, 1.0]);
        assert!((y[0] - 1f64.exp()).abs() < 1e-3);
    }

    #[test]
    fn hanging_down_and_upright() {
        let mut env = Acrobot::new();
        env.set_state([0.0; 4]);
        let (obs, r, term, trunc) = env.step_discrete(1).unwrap();
        // Gymnasium: env.unwrapped.state = np.zeros(4); env.step(1). cos(-pi/2) is not 0,
        // so the links drift by ~1e-17.
        assert_eq!(
            env.state(),
            [
                -7.61073181518892e-18,
                5.854409088606863e-18,
                -7.610731815188921e-17,
                5.854409088606864e-17
            ]
        );
        // The float32 observation as Gymnasium printed it (float64 repr of each float32).
        let recorded: [f64; 6] = [
            1.0,
            -7.610731651784023e-18,
            1.0,
            5.854409249242537e-18,
            -7.610731982656268e-17,
            5.854409166524476e-17,
        ];
        assert_eq!(obs.map(f64::from), recorded);
        assert_eq!((r, term, trunc), (-1.0, false, false));
        // Straight up: terminal, reward 0.
        env.set_state([PI, 0.0, 0.0, 0.0]);
        let (_, r, term, _) = env.step_discrete(1).unwrap();
        assert!(term && r == 0.0 && env.needs_reset());
        assert!(matches!(
            env.step_discrete(1),
            Err(EnvError::NeedsReset { .. })
        ));
    }

    #[test]
    fn truncated_at_500() {
        let mut env = Acrobot::new();
        env.set_state([0.0; 4]);
        env.elapsed = MAX_EPISODE_STEPS - 1;
        let (_, _, term, trunc) = env.step_discrete(1).unwrap();
        assert!(!term && trunc && env.needs_reset());
    }
}
