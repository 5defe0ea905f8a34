//! [`VecEnv`]: E environments stepped together, with automatic reset, for the actor process.
//!
//! Every id of [`crate::KNOWN_ENVS`] works. The envs are stored inline in a typed vector (an
//! enum with one arm per environment) and stepped through each environment's inherent
//! unchecked fast path: one monomorphic loop per environment, with no dynamic dispatch and
//! no allocation per step. Discrete environments (CartPole-v1, Acrobot-v1, MountainCar-v0)
//! take [`VecEnv::step_discrete`], continuous ones (MountainCarContinuous-v0, Pendulum-v1)
//! [`VecEnv::step_continuous`]; each refuses the other kind of action with
//! [`EnvError::InvalidAction`].

use std::borrow::Cow;

use crate::acrobot::Acrobot;
use crate::cartpole::CartPole;
use crate::env::{Env, EnvError, EnvSpec};
use crate::mountain_car::MountainCar;
use crate::mountain_car_continuous::MountainCarContinuous;
use crate::pendulum::Pendulum;
use crate::space::{Action, Space};

/// One episode that ended (terminated or truncated) during the last step of a [`VecEnv`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeStats {
    /// Which sub-environment.
    pub env_index: usize,
    /// Sum of the episode's rewards (the exact float64 rewards, accumulated in f64).
    pub episode_return: f64,
    /// Number of steps of the episode.
    pub length: u32,
}

/// A borrowed sub-environment of a [`VecEnv`] ([`VecEnv::env_ref`]), typed.
#[derive(Clone, Copy, Debug)]
pub enum EnvRef<'a> {
    CartPole(&'a CartPole),
    Acrobot(&'a Acrobot),
    MountainCar(&'a MountainCar),
    MountainCarContinuous(&'a MountainCarContinuous),
    Pendulum(&'a Pendulum),
}

/// What the vectorised loop needs of an environment (crate-private: implemented by the five
/// environments over their inherent fast paths).
pub(crate) trait Member: Clone {
    const OBS_DIM: usize;
    /// Every reward is exactly a float32 (CartPole's 1, Acrobot's -1/0, MountainCar's -1):
    /// the loop then writes only the f32 rewards ([`VecEnv::rewards_f64`] widens them when
    /// asked). A second store per env, or a widening pass after the loop, cost CartPole's
    /// loop 3-5% at E = 16.
    const F32_REWARDS: bool;
    type Obs: AsRef<[f32]> + Copy;
    fn fresh() -> Self;
    fn spec() -> &'static EnvSpec;
    fn reset_obs(&mut self, seed: Option<u64>) -> Self::Obs;
    fn elapsed(&self) -> u32;
    /// The float64 state, held exactly as given, 0 elapsed steps; panics on a wrong length.
    fn set_f64_state(&mut self, state: &[f64]) -> Self::Obs;
    fn state_vec(&self) -> Vec<f64>;
}

/// A discrete-action member: actions `0..N`.
pub(crate) trait DiscreteMember: Member {
    const N: u64;
    /// One step; `a < N` and a live episode are the caller's to guarantee.
    fn step_fast(&mut self, a: i64) -> (Self::Obs, f64, bool, bool);
}

/// A continuous-action member with a one-component Box `[LOW, HIGH]`.
pub(crate) trait ContinuousMember: Member {
    const LOW: f32;
    const HIGH: f32;
    /// One step; an action in `[LOW, HIGH]` and a live episode are the caller's to guarantee.
    fn step_fast(&mut self, a: f32) -> (Self::Obs, f64, bool, bool);
}

fn state_array<const N: usize>(id: &str, state: &[f64]) -> [f64; N] {
    state.try_into().unwrap_or_else(|_| {
        panic!(
            "{id}: a state has {N} components, got {} ({state:?})",
            state.len()
        )
    })
}

macro_rules! member {
    ($ty:ty, $dim:expr, $f32_rewards:expr, |$s:ident, $st:ident| $set:expr) => {
        impl Member for $ty {
            const OBS_DIM: usize = $dim;
            const F32_REWARDS: bool = $f32_rewards;
            type Obs = [f32; $dim];
            #[inline]
            fn fresh() -> Self {
                <$ty>::new()
            }
            #[inline]
            fn spec() -> &'static EnvSpec {
                <$ty>::spec_static()
            }
            #[inline]
            fn reset_obs(&mut self, seed: Option<u64>) -> Self::Obs {
                self.reset_array(seed)
            }
            #[inline]
            fn elapsed(&self) -> u32 {
                self.elapsed_steps()
            }
            fn set_f64_state(&mut self, state: &[f64]) -> Self::Obs {
                let $s = self;
                let $st = state_array(<$ty>::ID, state);
                $set
            }
            fn state_vec(&self) -> Vec<f64> {
                self.state().to_vec()
            }
        }
    };
}

member!(CartPole, 4, true, |e, s| e.reset_to(s));
member!(Acrobot, 6, true, |e, s| e.set_state(s));
member!(MountainCar, 2, true, |e, s| e.reset_to(s));
member!(MountainCarContinuous, 2, false, |e, s| e.reset_to(s));
member!(Pendulum, 3, false, |e, s| e.reset_to(s));

impl DiscreteMember for CartPole {
    const N: u64 = 2;
    #[inline(always)]
    fn step_fast(&mut self, a: i64) -> ([f32; 4], f64, bool, bool) {
        let (o, r, te, tr) = self.step_unchecked(a == 1);
        (o, r as f64, te, tr)
    }
}

impl DiscreteMember for Acrobot {
    const N: u64 = 3;
    #[inline(always)]
    fn step_fast(&mut self, a: i64) -> ([f32; 6], f64, bool, bool) {
        self.step_unchecked(a as usize)
    }
}

impl DiscreteMember for MountainCar {
    const N: u64 = 3;
    #[inline(always)]
    fn step_fast(&mut self, a: i64) -> ([f32; 2], f64, bool, bool) {
        self.step_unchecked(a)
    }
}

impl ContinuousMember for MountainCarContinuous {
    const LOW: f32 = crate::mountain_car_continuous::MIN_ACTION as f32;
    const HIGH: f32 = crate::mountain_car_continuous::MAX_ACTION as f32;
    #[inline(always)]
    fn step_fast(&mut self, a: f32) -> ([f32; 2], f64, bool, bool) {
        self.step_unchecked(a)
    }
}

impl ContinuousMember for Pendulum {
    const LOW: f32 = -(crate::pendulum::MAX_TORQUE as f32);
    const HIGH: f32 = crate::pendulum::MAX_TORQUE as f32;
    #[inline(always)]
    fn step_fast(&mut self, a: f32) -> ([f32; 3], f64, bool, bool) {
        self.step_unchecked(a)
    }
}

/// The sub-environments, one typed vector per environment.
#[derive(Debug)]
enum Envs {
    CartPole(Vec<CartPole>),
    Acrobot(Vec<Acrobot>),
    MountainCar(Vec<MountainCar>),
    MountainCarContinuous(Vec<MountainCarContinuous>),
    Pendulum(Vec<Pendulum>),
    /// A registered environment ([`crate::register`]), stepped through the [`Env`] trait.
    Custom(CustomEnvs),
}

/// Registered environments: boxed, stepped one by one through [`Env::step`], with the
/// episode length counted here (the trait does not report it).
struct CustomEnvs {
    envs: Vec<Box<dyn Env>>,
    spec: EnvSpec,
    elapsed: Vec<u32>,
}

impl std::fmt::Debug for CustomEnvs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "CustomEnvs({} x {})", self.envs.len(), self.spec.id)
    }
}

impl CustomEnvs {
    fn reset(&mut self, obs: &mut [f32], seed: Option<u64>) {
        let d = self.spec.observation_space.dim();
        for (i, (env, row)) in self
            .envs
            .iter_mut()
            .zip(obs.chunks_exact_mut(d))
            .enumerate()
        {
            row.copy_from_slice(env.reset(seed.map(|s| s.wrapping_add(i as u64))));
            self.elapsed[i] = 0;
        }
    }

    /// Steps env `i` with `action`, writes its outputs into `b`, resets it when the episode
    /// ended.
    fn step_one(&mut self, i: usize, action: Action<'_>, b: &mut Buffers) -> Result<(), EnvError> {
        let d = self.spec.observation_space.dim();
        let row = i * d..(i + 1) * d;
        let env = &mut self.envs[i];
        let r = env.step(action)?;
        b.final_obs[row.clone()].copy_from_slice(r.obs);
        b.rewards[i] = r.reward as f32;
        b.rewards_f64[i] = r.reward;
        b.terminated[i] = r.terminated;
        b.truncated[i] = r.truncated;
        b.returns[i] += r.reward;
        self.elapsed[i] += 1;
        if r.terminated || r.truncated {
            b.finished.push(EpisodeStats {
                env_index: i,
                episode_return: b.returns[i],
                length: self.elapsed[i],
            });
            b.returns[i] = 0.0;
            self.elapsed[i] = 0;
            let first = env.reset(None);
            b.obs[row].copy_from_slice(first);
        } else {
            b.obs[row].copy_from_slice(&b.final_obs[i * d..(i + 1) * d]);
        }
        Ok(())
    }
}

/// Runs `$body` with `$v` bound to the typed vector of whichever arm `$envs` is.
macro_rules! each {
    ($envs:expr, $v:ident => $body:expr) => {
        match $envs {
            Envs::CartPole($v) => $body,
            Envs::Acrobot($v) => $body,
            Envs::MountainCar($v) => $body,
            Envs::MountainCarContinuous($v) => $body,
            Envs::Pendulum($v) => $body,
            Envs::Custom(_) => unreachable!("custom environments are handled apart"),
        }
    };
}

/// The per-step output buffers, row-major `[E * obs_dim]` / `[E]`.
#[derive(Clone, Debug)]
struct Buffers {
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    rewards: Vec<f32>,
    rewards_f64: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    returns: Vec<f64>,
    finished: Vec<EpisodeStats>,
}

/// Steps every env of `envs` with its action, auto-resetting ended episodes; the one loop
/// that all environments share (monomorphised per environment and action kind).
#[inline(always)]
fn step_all<E: Member, A>(
    envs: &mut [E],
    actions: impl Iterator<Item = A>,
    b: &mut Buffers,
    mut step: impl FnMut(&mut E, A) -> (E::Obs, f64, bool, bool),
) {
    let Buffers {
        obs,
        final_obs,
        rewards,
        rewards_f64,
        terminated,
        truncated,
        returns,
        finished,
    } = b;
    finished.clear();
    let d = E::OBS_DIM;
    let iter = envs
        .iter_mut()
        .zip(actions)
        .zip(obs.chunks_exact_mut(d).zip(final_obs.chunks_exact_mut(d)))
        .zip(
            rewards
                .iter_mut()
                .zip(rewards_f64.iter_mut())
                .zip(returns.iter_mut()),
        )
        .zip(terminated.iter_mut().zip(truncated.iter_mut()));
    for (i, ((((env, a), (obs, fin)), ((rew, rew64), ret)), (term, trunc))) in iter.enumerate() {
        let (o, r, te, tr) = step(env, a);
        fin.copy_from_slice(o.as_ref());
        *rew = r as f32;
        if !E::F32_REWARDS {
            *rew64 = r;
        }
        *term = te;
        *trunc = tr;
        *ret += r;
        if te | tr {
            finished.push(EpisodeStats {
                env_index: i,
                episode_return: *ret,
                length: env.elapsed(),
            });
            *ret = 0.0;
            obs.copy_from_slice(env.reset_obs(None).as_ref());
        } else {
            obs.copy_from_slice(o.as_ref());
        }
    }
}

#[inline(always)]
fn step_discrete_all<E: DiscreteMember>(envs: &mut [E], actions: &[i64], b: &mut Buffers) {
    step_all(envs, actions.iter().copied(), b, E::step_fast)
}

#[inline(always)]
fn step_continuous_all<E: ContinuousMember>(envs: &mut [E], actions: &[f32], b: &mut Buffers) {
    step_all(envs, actions.iter().copied(), b, E::step_fast)
}

#[cold]
#[inline(never)]
fn bad_discrete(spec: &EnvSpec, actions: &[i64], num_envs: usize) -> EnvError {
    let space = spec.action_space.to_string();
    let n = match spec.action_space {
        Space::Discrete { n } => n as u64,
        Space::Box { .. } => {
            return EnvError::InvalidAction {
                env: spec.id,
                action: format!("{} discrete actions", actions.len()),
                space: format!("{space}: continuous actions (VecEnv::step_continuous)"),
            }
        }
    };
    if actions.len() != num_envs {
        EnvError::InvalidAction {
            env: spec.id,
            action: format!("slice of {} actions", actions.len()),
            space: format!("exactly {num_envs} actions (one per env), each {space}"),
        }
    } else {
        let i = actions.iter().position(|&a| a as u64 >= n).unwrap_or(0);
        EnvError::InvalidAction {
            env: spec.id,
            action: format!("{} for env {i}", actions[i]),
            space,
        }
    }
}

#[cold]
#[inline(never)]
fn bad_continuous(spec: &EnvSpec, actions: &[f32], num_envs: usize) -> EnvError {
    let space = spec.action_space.to_string();
    let dim = match &spec.action_space {
        Space::Box { low, .. } => low.len(),
        Space::Discrete { .. } => {
            return EnvError::InvalidAction {
                env: spec.id,
                action: format!("{} continuous actions", actions.len()),
                space: format!("{space}: discrete actions (VecEnv::step_discrete)"),
            }
        }
    };
    if actions.len() != num_envs * dim {
        EnvError::InvalidAction {
            env: spec.id,
            action: format!("slice of {} values", actions.len()),
            space: format!(
                "exactly {} values ({num_envs} envs x {dim} per action, row-major), each action {space}",
                num_envs * dim
            ),
        }
    } else {
        let i = actions
            .chunks_exact(dim)
            .position(|a| !spec.action_space.contains_continuous(a))
            .unwrap_or(0);
        EnvError::InvalidAction {
            env: spec.id,
            action: format!(
                "{} for env {i}",
                crate::Action::Continuous(&actions[i * dim..(i + 1) * dim])
            ),
            space,
        }
    }
}

/// E environments with automatic reset. Buffers are row-major `[E * obs_dim]` / `[E]`.
#[derive(Debug)]
pub struct VecEnv {
    envs: Envs,
    buf: Buffers,
    needs_reset: bool,
}

impl VecEnv {
    /// `num_envs` un-reset environments `id` (any of [`crate::KNOWN_ENVS`]; each rng seeded
    /// from OS entropy); call [`Self::reset`] before the first step. Error:
    /// [`EnvError::UnknownEnv`].
    pub fn new(id: &str, num_envs: usize) -> Result<Self, EnvError> {
        fn fresh<E: Member>(n: usize) -> Vec<E> {
            (0..n).map(|_| E::fresh()).collect()
        }
        let envs = match id {
            CartPole::ID => Envs::CartPole(fresh(num_envs)),
            Acrobot::ID => Envs::Acrobot(fresh(num_envs)),
            MountainCar::ID => Envs::MountainCar(fresh(num_envs)),
            MountainCarContinuous::ID => Envs::MountainCarContinuous(fresh(num_envs)),
            Pendulum::ID => Envs::Pendulum(fresh(num_envs)),
            _ => {
                let factory = crate::env::registered(id)
                    .ok_or_else(|| EnvError::UnknownEnv { id: id.to_owned() })?;
                let envs: Vec<Box<dyn Env>> = (0..num_envs).map(|_| factory()).collect();
                let spec = envs
                    .first()
                    .map(|e| e.spec().clone())
                    .unwrap_or_else(|| factory().spec().clone());
                Envs::Custom(CustomEnvs {
                    envs,
                    spec,
                    elapsed: vec![0; num_envs],
                })
            }
        };
        let d = match &envs {
            Envs::Custom(c) => c.spec.observation_space.dim(),
            typed => each!(typed, v => obs_dim_of(v)),
        };
        Ok(VecEnv {
            envs,
            buf: Buffers {
                obs: vec![0.0; num_envs * d],
                final_obs: vec![0.0; num_envs * d],
                rewards: vec![0.0; num_envs],
                rewards_f64: vec![0.0; num_envs],
                terminated: vec![false; num_envs],
                truncated: vec![false; num_envs],
                returns: vec![0.0; num_envs],
                finished: Vec::with_capacity(num_envs),
            },
            needs_reset: true,
        })
    }

    #[inline]
    pub fn num_envs(&self) -> usize {
        self.buf.rewards.len()
    }

    /// Length of one observation row (`spec().observation_space.dim()`).
    #[inline]
    pub fn obs_dim(&self) -> usize {
        match &self.envs {
            Envs::Custom(c) => c.spec.observation_space.dim(),
            typed => each!(typed, v => obs_dim_of(v)),
        }
    }

    /// Values per action: 1 for a discrete action space (one index), the Box's dimension for
    /// a continuous one (`spec().action_space.dim()`).
    #[inline]
    pub fn action_dim(&self) -> usize {
        self.spec().action_space.dim()
    }

    pub fn spec(&self) -> &EnvSpec {
        match &self.envs {
            Envs::Custom(c) => &c.spec,
            typed => each!(typed, v => spec_of(v)),
        }
    }

    /// Resets all; env i is seeded with seed.wrapping_add(i) when Some (None continues each
    /// env's rng). Returns `[E * obs_dim]` row-major. Clears rewards, flags and finished
    /// episodes; `final_observations()` equals the returned observations.
    pub fn reset(&mut self, seed: Option<u64>) -> &[f32] {
        let obs = &mut self.buf.obs;
        match &mut self.envs {
            Envs::Custom(c) => c.reset(obs, seed),
            typed => each!(typed, v => reset_all(v, obs, seed)),
        }
        let b = &mut self.buf;
        b.final_obs.copy_from_slice(&b.obs);
        b.rewards.fill(0.0);
        b.rewards_f64.fill(0.0);
        b.terminated.fill(false);
        b.truncated.fill(false);
        b.returns.fill(0.0);
        b.finished.clear();
        self.needs_reset = false;
        &self.buf.obs
    }

    /// One step of every env with discrete actions (len `E`). Envs whose episode ended are
    /// reset at once (rng continues), so observations() is the new episode's first
    /// observation for them; the ended episode's last observation is in
    /// `final_observations()` and its statistics in `finished_episodes()`.
    ///
    /// Errors (nothing is stepped): [`EnvError::InvalidAction`] if `actions.len() != E`, an
    /// action is outside the action space, or the action space is continuous (use
    /// [`Self::step_continuous`]); [`EnvError::NeedsReset`] before the first reset.
    pub fn step_discrete(&mut self, actions: &[i64]) -> Result<(), EnvError> {
        if self.needs_reset {
            return Err(EnvError::NeedsReset {
                env: self.spec().id,
            });
        }
        let n = self.num_envs();
        // `|` rather than `||`: one vectorisable pass with no early exit.
        let valid = |k: u64| {
            actions.len() == n && !actions.iter().fold(false, |bad, &a| bad | (a as u64 >= k))
        };
        let b = &mut self.buf;
        match &mut self.envs {
            Envs::CartPole(v) if valid(CartPole::N) => step_discrete_all(v, actions, b),
            Envs::Acrobot(v) if valid(Acrobot::N) => step_discrete_all(v, actions, b),
            Envs::MountainCar(v) if valid(MountainCar::N) => step_discrete_all(v, actions, b),
            Envs::Custom(c)
                if c.spec.action_space.is_discrete() && valid(c.spec.action_space.n()) =>
            {
                b.finished.clear();
                for (i, &a) in actions.iter().enumerate() {
                    c.step_one(i, Action::Discrete(a), b)?;
                }
            }
            _ => return Err(bad_discrete(self.spec(), actions, n)),
        }
        Ok(())
    }

    /// One step of every env with continuous actions: `actions` is `[E * action_dim()]`
    /// row-major (env i's action is `actions[i * action_dim()..(i + 1) * action_dim()]`).
    /// Automatic reset as in [`Self::step_discrete`]. The actions must be elements of the
    /// action space: a policy's unbounded (e.g. Gaussian) samples are to be clipped to
    /// `spec().action_space` by the caller (what Gymnasium's `ClipAction` wrapper does;
    /// MountainCarContinuous-v0's reward then uses the clipped action).
    ///
    /// Errors (nothing is stepped): [`EnvError::InvalidAction`] if
    /// `actions.len() != E * action_dim()`, a component is outside its bounds or NaN, or the
    /// action space is discrete (use [`Self::step_discrete`]); [`EnvError::NeedsReset`]
    /// before the first reset.
    pub fn step_continuous(&mut self, actions: &[f32]) -> Result<(), EnvError> {
        if self.needs_reset {
            return Err(EnvError::NeedsReset {
                env: self.spec().id,
            });
        }
        let n = self.num_envs();
        let valid = |lo: f32, hi: f32| {
            actions.len() == n
                && !actions
                    .iter()
                    .fold(false, |bad, &a| bad | !(lo <= a && a <= hi))
        };
        let b = &mut self.buf;
        match &mut self.envs {
            Envs::MountainCarContinuous(v)
                if valid(MountainCarContinuous::LOW, MountainCarContinuous::HIGH) =>
            {
                step_continuous_all(v, actions, b)
            }
            Envs::Pendulum(v) if valid(Pendulum::LOW, Pendulum::HIGH) => {
                step_continuous_all(v, actions, b)
            }
            Envs::Custom(c)
                if !c.spec.action_space.is_discrete()
                    && actions.len() == n * c.spec.action_space.dim()
                    && actions
                        .chunks_exact(c.spec.action_space.dim())
                        .all(|a| c.spec.action_space.contains_continuous(a)) =>
            {
                b.finished.clear();
                let d = c.spec.action_space.dim();
                for (i, a) in actions.chunks_exact(d).enumerate() {
                    c.step_one(i, Action::Continuous(a), b)?;
                }
            }
            _ => return Err(bad_continuous(self.spec(), actions, n)),
        }
        Ok(())
    }

    /// `[E * obs_dim]` after the last step / reset.
    #[inline]
    pub fn observations(&self) -> &[f32] {
        &self.buf.obs
    }

    /// `[E]`: rewards of the last step, rounded to f32 (exact for CartPole-v1, Acrobot-v1
    /// and MountainCar-v0; [`Self::rewards_f64`] has Gymnasium's float64 values).
    #[inline]
    pub fn rewards(&self) -> &[f32] {
        &self.buf.rewards
    }

    /// `[E]`: rewards of the last step, float64 as Gymnasium computes them. Borrowed for
    /// MountainCarContinuous-v0 and Pendulum-v1; for the environments whose rewards are all
    /// float32 values (CartPole-v1, Acrobot-v1, MountainCar-v0) the f32 rewards widened, in
    /// a new vector (the stepping loop does not keep a second copy for them).
    pub fn rewards_f64(&self) -> Cow<'_, [f64]> {
        let f32_rewards = match &self.envs {
            Envs::Custom(_) => false,
            typed => each!(typed, v => f32_rewards_of(v)),
        };
        if f32_rewards {
            Cow::Owned(self.buf.rewards.iter().map(|&r| r as f64).collect())
        } else {
            Cow::Borrowed(&self.buf.rewards_f64)
        }
    }

    /// `[E]`: `terminated` of the last step.
    #[inline]
    pub fn terminated(&self) -> &[bool] {
        &self.buf.terminated
    }

    /// `[E]`: `truncated` of the last step.
    #[inline]
    pub fn truncated(&self) -> &[bool] {
        &self.buf.truncated
    }

    /// `[E * obs_dim]`: row i is the observation the last step produced, before any automatic
    /// reset, i.e. the last observation of the episode that ended where
    /// `terminated[i] || truncated[i]` (needed to bootstrap truncated episodes); elsewhere it
    /// equals the row of `observations()`.
    #[inline]
    pub fn final_observations(&self) -> &[f32] {
        &self.buf.final_obs
    }

    /// Episodes that ended in the last step, in env order.
    #[inline]
    pub fn finished_episodes(&self) -> &[EpisodeStats] {
        &self.buf.finished
    }

    /// Sub-environment `i` of a CartPole-v1 VecEnv (read-only: its state, elapsed steps).
    /// Panics if `i >= num_envs()` or the environment is another one (see
    /// [`Self::env_ref`]).
    pub fn env(&self, i: usize) -> &CartPole {
        match &self.envs {
            Envs::CartPole(v) => &v[i],
            _ => panic!(
                "VecEnv::env returns a CartPole; this VecEnv holds {} (use env_ref)",
                self.spec().id
            ),
        }
    }

    /// Sub-environment `i`, whichever environment it is. Panics if `i >= num_envs()`.
    pub fn env_ref(&self, i: usize) -> EnvRef<'_> {
        match &self.envs {
            Envs::CartPole(v) => EnvRef::CartPole(&v[i]),
            Envs::Acrobot(v) => EnvRef::Acrobot(&v[i]),
            Envs::MountainCar(v) => EnvRef::MountainCar(&v[i]),
            Envs::MountainCarContinuous(v) => EnvRef::MountainCarContinuous(&v[i]),
            Envs::Pendulum(v) => EnvRef::Pendulum(&v[i]),
            Envs::Custom(c) => panic!("env_ref: {} is a registered environment", c.spec.id),
        }
    }

    /// `[E]`: the return of each env's current episode so far (0 right after a reset; an
    /// episode that just ended has its return in `finished_episodes()`).
    #[inline]
    pub fn returns_so_far(&self) -> &[f64] {
        &self.buf.returns
    }

    /// Drops the sub-environments `i` with `keep[i]` false; the others, in their order, keep
    /// their state, elapsed steps, episode return so far and rows of every buffer, and
    /// `finished_episodes()` is emptied. An evaluation steps only the episodes still
    /// running this way (each env plays one episode there). Panics if
    /// `keep.len() != num_envs()`.
    pub fn keep_only(&mut self, keep: &[bool]) {
        assert_eq!(
            keep.len(),
            self.num_envs(),
            "VecEnv::keep_only: one flag per env"
        );
        let d = self.obs_dim();
        match &mut self.envs {
            Envs::Custom(c) => {
                retain_rows(&mut c.envs, 1, keep);
                retain_rows(&mut c.elapsed, 1, keep);
            }
            typed => each!(typed, v => retain_rows(v, 1, keep)),
        }
        let b = &mut self.buf;
        retain_rows(&mut b.obs, d, keep);
        retain_rows(&mut b.final_obs, d, keep);
        retain_rows(&mut b.rewards, 1, keep);
        retain_rows(&mut b.rewards_f64, 1, keep);
        retain_rows(&mut b.terminated, 1, keep);
        retain_rows(&mut b.truncated, 1, keep);
        retain_rows(&mut b.returns, 1, keep);
        b.finished.clear();
    }

    /// Steps sub-environment `i` has taken since its last reset. Panics if `i >= num_envs()`.
    pub fn elapsed_steps(&self, i: usize) -> u32 {
        match &self.envs {
            Envs::Custom(c) => c.elapsed[i],
            typed => each!(typed, v => v[i].elapsed()),
        }
    }

    /// The internal state of sub-environment `i` as float64 (each environment's `state()`).
    /// Panics if `i >= num_envs()` or the environment is a registered one (the [`Env`]
    /// trait does not expose a state).
    pub fn state(&self, i: usize) -> Vec<f64> {
        each!(&self.envs, v => v[i].state_vec())
    }

    /// Puts sub-environment `i` in `state` with 0 elapsed steps and a fresh episode return
    /// (for tests); updates its rows of `observations()` and `final_observations()`. For
    /// CartPole-v1 and Acrobot-v1 (4 state components); see [`Self::set_env_state`]. Panics
    /// if `i >= num_envs()` or the environment's state has another length.
    pub fn set_state(&mut self, i: usize, state: [f64; 4]) {
        self.set_env_state(i, &state);
    }

    /// Puts sub-environment `i` in the float64 state `state` (held exactly as given, e.g.
    /// Acrobot's `set_state`, MountainCarContinuous's `reset_to`) with 0 elapsed steps and a
    /// fresh episode return (for tests); updates its rows of `observations()` and
    /// `final_observations()`. Panics if `i >= num_envs()` or `state` has the wrong length.
    pub fn set_env_state(&mut self, i: usize, state: &[f64]) {
        let d = self.obs_dim();
        let row = i * d..(i + 1) * d;
        let b = &mut self.buf;
        each!(&mut self.envs, v => {
            let o = v[i].set_f64_state(state);
            b.obs[row.clone()].copy_from_slice(o.as_ref());
            b.final_obs[row].copy_from_slice(o.as_ref());
        });
        b.returns[i] = 0.0;
    }
}

/// Keeps the rows (`d` elements each) of `v` whose flag in `keep` is true, in order.
fn retain_rows<T>(v: &mut Vec<T>, d: usize, keep: &[bool]) {
    let mut flags = keep.iter().flat_map(|&k| std::iter::repeat_n(k, d));
    v.retain(|_| flags.next().unwrap_or(false));
}

#[inline]
fn obs_dim_of<E: Member>(_: &[E]) -> usize {
    E::OBS_DIM
}

#[inline]
fn f32_rewards_of<E: Member>(_: &[E]) -> bool {
    E::F32_REWARDS
}

#[inline]
fn spec_of<E: Member>(_: &[E]) -> &'static EnvSpec {
    E::spec()
}

fn reset_all<E: Member>(envs: &mut [E], obs: &mut [f32], seed: Option<u64>) {
    for (i, (env, row)) in envs
        .iter_mut()
        .zip(obs.chunks_exact_mut(E::OBS_DIM))
        .enumerate()
    {
        row.copy_from_slice(
            env.reset_obs(seed.map(|s| s.wrapping_add(i as u64)))
                .as_ref(),
        );
    }
}
