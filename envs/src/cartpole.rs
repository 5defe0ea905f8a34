//! Gymnasium 1.x `CartPole-v1`, reproduced bit for bit (the `TimeLimit(500)` wrapper
//! included).
//!
//! The internal state `[x, x_dot, theta, theta_dot]` is `f64`; the observation is the state
//! cast to `f32` per element. One step is Gymnasium's Euler update with its operations in
//! the same order (`temp`, `thetaacc`, `xacc`, then `x`, `x_dot`, `theta`, `theta_dot`) and
//! the platform's `sin`/`cos`; `tests/golden.rs` checks this against recorded episodes.
//!
//! Reset draws each state component uniformly from `[-0.05, 0.05)` with this env's own
//! [`StdRng`]; seeded runs repeat exactly, but numpy's generator is not reproduced, so the
//! values differ from Gymnasium's for the same seed.

use std::sync::LazyLock;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::env::{Env, EnvError, EnvSpec, StepResult};
use crate::space::{Action, Space};

pub const GRAVITY: f64 = 9.8;
pub const MASSCART: f64 = 1.0;
pub const MASSPOLE: f64 = 0.1;
pub const TOTAL_MASS: f64 = MASSPOLE + MASSCART;
/// Half the pole's length.
pub const LENGTH: f64 = 0.5;
pub const POLEMASS_LENGTH: f64 = MASSPOLE * LENGTH;
pub const FORCE_MAG: f64 = 10.0;
/// Seconds between state updates.
pub const TAU: f64 = 0.02;
/// The episode terminates when `|theta|` exceeds this (12 degrees).
pub const THETA_THRESHOLD_RADIANS: f64 = 12.0 * 2.0 * std::f64::consts::PI / 360.0;
/// The episode terminates when `|x|` exceeds this.
pub const X_THRESHOLD: f64 = 2.4;
/// `TimeLimit` of `CartPole-v1`.
pub const MAX_EPISODE_STEPS: u32 = 500;
/// Bounds of the reset distribution, `[RESET_LOW, RESET_HIGH)`.
pub const RESET_LOW: f64 = -0.05;
pub const RESET_HIGH: f64 = 0.05;

static SPEC: LazyLock<EnvSpec> = LazyLock::new(|| {
    let high = [
        (X_THRESHOLD * 2.0) as f32,
        f32::INFINITY,
        (THETA_THRESHOLD_RADIANS * 2.0) as f32,
        f32::INFINITY,
    ];
    EnvSpec {
        id: CartPole::ID,
        observation_space: Space::Box {
            low: high.iter().map(|h| -h).collect(),
            high: high.to_vec(),
        },
        action_space: Space::Discrete { n: 2 },
        max_episode_steps: MAX_EPISODE_STEPS,
        reward_threshold: 475.0,
        // 1 per step, the terminating step included.
        reward_range: (1.0, 1.0),
        max_episode_return: MAX_EPISODE_STEPS as f64,
    }
});

/// What [`CartPole::step_discrete`] returns: `(observation, reward, terminated, truncated)`.
pub type CartPoleStep = ([f32; 4], f32, bool, bool);

/// `CartPole-v1` with its `TimeLimit`. Starts un-reset: call [`Env::reset`] (or
/// [`CartPole::reset_to`]) before stepping, otherwise `step` gives [`EnvError::NeedsReset`].
#[derive(Clone, Debug)]
pub struct CartPole {
    /// `[x, theta, x_dot, theta_dot]`: positions and velocities paired, so that the
    /// compiler's two-lane loads of the next step match the two-lane stores of this one
    /// (with Gymnasium's order a 16-byte load straddled two stores, and the failed store
    /// forwarding sat on the critical path: about 10 ns per step).
    pair_state: [f64; 4],
    obs: [f32; 4],
    elapsed: u32,
    /// True before the first reset and after the episode ended.
    needs_reset: bool,
    rng: StdRng,
}

impl Default for CartPole {
    fn default() -> Self {
        Self::new()
    }
}

#[inline(always)]
fn to_obs(s: [f64; 4]) -> [f32; 4] {
    [s[0] as f32, s[1] as f32, s[2] as f32, s[3] as f32]
}

#[inline(always)]
fn to_pairs([x, x_dot, theta, theta_dot]: [f64; 4]) -> [f64; 4] {
    [x, theta, x_dot, theta_dot]
}

#[inline(always)]
fn from_pairs([x, theta, x_dot, theta_dot]: [f64; 4]) -> [f64; 4] {
    [x, x_dot, theta, theta_dot]
}

/// One Euler step of Gymnasium's dynamics; `push_right` is action 1. (LLVM turns the
/// separate `cos`/`sin` into one glibc `sincos` call, which returns the same bits; the golden
/// tests check it.)
#[inline(always)]
fn dynamics(s: [f64; 4], push_right: bool) -> [f64; 4] {
    let [x, x_dot, theta, theta_dot] = s;
    let force = if push_right { FORCE_MAG } else { -FORCE_MAG };
    let costheta = theta.cos();
    let sintheta = theta.sin();
    let temp = (force + POLEMASS_LENGTH * (theta_dot * theta_dot) * sintheta) / TOTAL_MASS;
    let thetaacc = (GRAVITY * sintheta - costheta * temp)
        / (LENGTH * (4.0 / 3.0 - MASSPOLE * (costheta * costheta) / TOTAL_MASS));
    let xacc = temp - POLEMASS_LENGTH * thetaacc * costheta / TOTAL_MASS;
    [
        x + TAU * x_dot,
        x_dot + TAU * xacc,
        theta + TAU * theta_dot,
        theta_dot + TAU * thetaacc,
    ]
}

/// Gymnasium's comparisons as written: a NaN state does not terminate (a `contains`
/// form would flip that).
#[allow(clippy::manual_range_contains)]
#[inline(always)]
fn is_terminal(s: &[f64; 4]) -> bool {
    let (x, theta) = (s[0], s[2]);
    x < -X_THRESHOLD
        || x > X_THRESHOLD
        || theta < -THETA_THRESHOLD_RADIANS
        || theta > THETA_THRESHOLD_RADIANS
}

#[cold]
#[inline(never)]
fn invalid_action(action: String) -> EnvError {
    EnvError::InvalidAction {
        env: CartPole::ID,
        action,
        space: SPEC.action_space.to_string(),
    }
}

#[cold]
#[inline(never)]
fn needs_reset() -> EnvError {
    EnvError::NeedsReset { env: CartPole::ID }
}

impl CartPole {
    pub const ID: &'static str = "CartPole-v1";

    /// A new, un-reset env whose generator is seeded from OS entropy (like Gymnasium's
    /// first unseeded reset); `reset(Some(seed))` reseeds it.
    pub fn new() -> Self {
        CartPole {
            pair_state: [0.0; 4],
            obs: [0.0; 4],
            elapsed: 0,
            needs_reset: true,
            rng: StdRng::from_os_rng(),
        }
    }

    /// The spec (also available through [`Env::spec`]).
    pub fn spec_static() -> &'static EnvSpec {
        &SPEC
    }

    /// Puts the env in `state` with 0 elapsed steps (the rng is untouched); returns the
    /// observation. For tests and golden replays.
    pub fn reset_to(&mut self, state: [f64; 4]) -> [f32; 4] {
        self.pair_state = to_pairs(state);
        self.obs = to_obs(state);
        self.elapsed = 0;
        self.needs_reset = false;
        self.obs
    }

    /// Gymnasium's reset as an array; see [`Env::reset`].
    #[inline]
    pub fn reset_array(&mut self, seed: Option<u64>) -> [f32; 4] {
        if let Some(seed) = seed {
            self.rng = StdRng::seed_from_u64(seed);
        }
        let mut s = [0.0; 4];
        for v in &mut s {
            *v = self.uniform_reset_value();
        }
        self.reset_to(s)
    }

    /// Uniform in `[RESET_LOW, RESET_HIGH)` (rejects the rare rounding onto `RESET_HIGH`).
    #[inline]
    fn uniform_reset_value(&mut self) -> f64 {
        loop {
            let u: f64 = self.rng.random(); // [0, 1), 53 random bits
            let v = RESET_LOW + (RESET_HIGH - RESET_LOW) * u;
            if v < RESET_HIGH {
                return v;
            }
        }
    }

    /// The internal float64 state `[x, x_dot, theta, theta_dot]`.
    #[inline]
    pub fn state(&self) -> [f64; 4] {
        from_pairs(self.pair_state)
    }

    /// The current observation (the state cast to f32).
    #[inline]
    pub fn observation(&self) -> [f32; 4] {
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

    /// One step with action 0 (push left) or 1 (push right). Returns
    /// `(obs, reward, terminated, truncated)` ([`CartPoleStep`]); reward is 1.0 on every
    /// step including the terminating one; `truncated` is true at elapsed step 500 (also when
    /// `terminated` is). Errors: [`EnvError::InvalidAction`] for any other action,
    /// [`EnvError::NeedsReset`] after the episode ended.
    #[inline]
    pub fn step_discrete(&mut self, action: i64) -> Result<CartPoleStep, EnvError> {
        if self.needs_reset {
            return Err(needs_reset());
        }
        if action as u64 > 1 {
            return Err(invalid_action(action.to_string()));
        }
        Ok(self.step_unchecked(action == 1))
    }

    /// [`Self::step_discrete`] without checks (the caller guarantees a valid action and a
    /// live episode).
    #[inline(always)]
    pub(crate) fn step_unchecked(&mut self, push_right: bool) -> CartPoleStep {
        let s = dynamics(from_pairs(self.pair_state), push_right);
        self.pair_state = to_pairs(s);
        self.obs = to_obs(s);
        self.elapsed += 1;
        let terminated = is_terminal(&s);
        let truncated = self.elapsed >= MAX_EPISODE_STEPS;
        self.needs_reset = terminated | truncated;
        (self.obs, 1.0, terminated, truncated)
    }
}

impl Env for CartPole {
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
            Action::Continuous(_) => return Err(invalid_action(action.to_string())),
        };
        Ok(StepResult {
            obs: &self.obs,
            reward: reward as f64,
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
        assert_eq!(TOTAL_MASS, 1.1);
        assert_eq!(POLEMASS_LENGTH, 0.05);
        // Python: 12 * 2 * math.pi / 360
        assert_eq!(
            THETA_THRESHOLD_RADIANS.to_bits(),
            0.20943951023931953f64.to_bits()
        );
        let spec = CartPole::spec_static();
        assert_eq!(spec.observation_space.dim(), 4);
        assert_eq!(spec.action_space, Space::Discrete { n: 2 });
        assert_eq!(spec.max_episode_steps, 500);
    }

    #[test]
    fn step_before_reset_needs_reset() {
        let mut env = CartPole::new();
        assert_eq!(
            env.step_discrete(0),
            Err(EnvError::NeedsReset { env: "CartPole-v1" })
        );
    }

    #[test]
    fn terminal_step_and_reward() {
        let mut env = CartPole::new();
        // Just inside the x threshold moving right fast: terminates next step.
        env.reset_to([2.39, 5.0, 0.0, 0.0]);
        let (obs, r, term, trunc) = env.step_discrete(1).unwrap();
        assert!(term && !trunc);
        assert_eq!(r, 1.0);
        assert_eq!(obs, to_obs(env.state()));
        assert!(env.needs_reset());
        assert!(matches!(
            env.step_discrete(1),
            Err(EnvError::NeedsReset { .. })
        ));
    }

    #[test]
    fn terminated_and_truncated_together_at_500() {
        let mut env = CartPole::new();
        env.reset_to([2.39, 5.0, 0.0, 0.0]);
        env.elapsed = MAX_EPISODE_STEPS - 1;
        let (_, r, term, trunc) = env.step_discrete(1).unwrap();
        assert!(term && trunc && r == 1.0);
        assert!(env.needs_reset());
        env.reset_to([0.0; 4]);
        env.elapsed = MAX_EPISODE_STEPS - 2;
        assert!(!env.step_discrete(0).unwrap().3);
        assert!(env.step_discrete(0).unwrap().3);
        assert_eq!(env.elapsed_steps(), 500);
    }
}
