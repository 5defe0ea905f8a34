//! [`VecEnv`]: E environments stepped together, with automatic reset, for the actor process.
//!
//! Specialised to [`CartPole`] (the only id in [`crate::KNOWN_ENVS`]): the envs are stored
//! inline and stepped through the inherent unchecked fast path, with no dynamic dispatch and
//! no allocation per step. Adding another environment means turning `envs` into an enum of
//! typed vectors (one arm per environment) so that each arm keeps a monomorphic loop.

use crate::cartpole::{CartPole, CartPoleStep};
use crate::env::{EnvError, EnvSpec};

/// One episode that ended (terminated or truncated) during the last [`VecEnv::step_discrete`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeStats {
    /// Which sub-environment.
    pub env_index: usize,
    /// Sum of the episode's rewards (accumulated in f64).
    pub episode_return: f64,
    /// Number of steps of the episode.
    pub length: u32,
}

/// E environments with automatic reset. Buffers are row-major `[E * obs_dim]` / `[E]`.
#[derive(Clone, Debug)]
pub struct VecEnv {
    envs: Vec<CartPole>,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    returns: Vec<f64>,
    finished: Vec<EpisodeStats>,
    needs_reset: bool,
}

const OBS_DIM: usize = 4;

#[cold]
#[inline(never)]
fn bad_actions(actions: &[i64], num_envs: usize) -> EnvError {
    let space = CartPole::spec_static().action_space.to_string();
    if actions.len() != num_envs {
        EnvError::InvalidAction {
            env: CartPole::ID,
            action: format!("slice of {} actions", actions.len()),
            space: format!("exactly {num_envs} actions (one per env), each {space}"),
        }
    } else {
        let i = actions.iter().position(|&a| a as u64 > 1).unwrap_or(0);
        EnvError::InvalidAction {
            env: CartPole::ID,
            action: format!("{} for env {i}", actions[i]),
            space,
        }
    }
}

impl VecEnv {
    /// `num_envs` un-reset environments `id` (each rng seeded from OS entropy); call
    /// [`Self::reset`] before the first step. Error: [`EnvError::UnknownEnv`].
    pub fn new(id: &str, num_envs: usize) -> Result<Self, EnvError> {
        if id != CartPole::ID {
            return Err(EnvError::UnknownEnv { id: id.to_owned() });
        }
        Ok(VecEnv {
            envs: (0..num_envs).map(|_| CartPole::new()).collect(),
            obs: vec![0.0; num_envs * OBS_DIM],
            final_obs: vec![0.0; num_envs * OBS_DIM],
            rewards: vec![0.0; num_envs],
            terminated: vec![false; num_envs],
            truncated: vec![false; num_envs],
            returns: vec![0.0; num_envs],
            finished: Vec::with_capacity(num_envs),
            needs_reset: true,
        })
    }

    #[inline]
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Length of one observation row (`spec().observation_space.dim()`).
    #[inline]
    pub fn obs_dim(&self) -> usize {
        OBS_DIM
    }

    pub fn spec(&self) -> &EnvSpec {
        CartPole::spec_static()
    }

    /// Resets all; env i is seeded with seed.wrapping_add(i) when Some (None continues each
    /// env's rng). Returns `[E * obs_dim]` row-major. Clears rewards, flags and finished
    /// episodes; `final_observations()` equals the returned observations.
    pub fn reset(&mut self, seed: Option<u64>) -> &[f32] {
        for (i, (env, row)) in self
            .envs
            .iter_mut()
            .zip(self.obs.chunks_exact_mut(OBS_DIM))
            .enumerate()
        {
            row.copy_from_slice(&env.reset_array(seed.map(|s| s.wrapping_add(i as u64))));
        }
        self.final_obs.copy_from_slice(&self.obs);
        self.rewards.fill(0.0);
        self.terminated.fill(false);
        self.truncated.fill(false);
        self.returns.fill(0.0);
        self.finished.clear();
        self.needs_reset = false;
        &self.obs
    }

    /// One step of every env with discrete actions (len `E`). Envs whose episode ended are
    /// reset at once (rng continues), so observations() is the new episode's first
    /// observation for them; the ended episode's last observation is in
    /// `final_observations()` and its statistics in `finished_episodes()`.
    ///
    /// Errors (nothing is stepped): [`EnvError::InvalidAction`] if `actions.len() != E` or an
    /// action is outside the action space; [`EnvError::NeedsReset`] before the first reset.
    pub fn step_discrete(&mut self, actions: &[i64]) -> Result<(), EnvError> {
        if self.needs_reset {
            return Err(EnvError::NeedsReset { env: CartPole::ID });
        }
        let n = self.envs.len();
        // `|` rather than `||`: one vectorisable pass with no early exit.
        if actions.len() != n || actions.iter().fold(false, |bad, &a| bad | (a as u64 > 1)) {
            return Err(bad_actions(actions, n));
        }
        self.finished.clear();
        let iter = self
            .envs
            .iter_mut()
            .zip(actions)
            .zip(
                self.obs
                    .chunks_exact_mut(OBS_DIM)
                    .zip(self.final_obs.chunks_exact_mut(OBS_DIM)),
            )
            .zip(self.rewards.iter_mut().zip(self.returns.iter_mut()))
            .zip(self.terminated.iter_mut().zip(self.truncated.iter_mut()));
        for (i, ((((env, &a), (obs, fin)), (rew, ret)), (term, trunc))) in iter.enumerate() {
            let (o, r, te, tr): CartPoleStep = env.step_unchecked(a == 1);
            fin.copy_from_slice(&o);
            *rew = r;
            *term = te;
            *trunc = tr;
            *ret += r as f64;
            if te | tr {
                self.finished.push(EpisodeStats {
                    env_index: i,
                    episode_return: *ret,
                    length: env.elapsed_steps(),
                });
                *ret = 0.0;
                obs.copy_from_slice(&env.reset_array(None));
            } else {
                obs.copy_from_slice(&o);
            }
        }
        Ok(())
    }

    /// `[E * obs_dim]` after the last step / reset.
    #[inline]
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }

    /// `[E]`: rewards of the last step.
    #[inline]
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }

    /// `[E]`: `terminated` of the last step.
    #[inline]
    pub fn terminated(&self) -> &[bool] {
        &self.terminated
    }

    /// `[E]`: `truncated` of the last step.
    #[inline]
    pub fn truncated(&self) -> &[bool] {
        &self.truncated
    }

    /// `[E * obs_dim]`: row i is the observation the last step produced, before any automatic
    /// reset, i.e. the last observation of the episode that ended where
    /// `terminated[i] || truncated[i]` (needed to bootstrap truncated episodes); elsewhere it
    /// equals the row of `observations()`.
    #[inline]
    pub fn final_observations(&self) -> &[f32] {
        &self.final_obs
    }

    /// Episodes that ended in the last step, in env order.
    #[inline]
    pub fn finished_episodes(&self) -> &[EpisodeStats] {
        &self.finished
    }

    /// Sub-environment `i` (read-only: its state, elapsed steps).
    pub fn env(&self, i: usize) -> &CartPole {
        &self.envs[i]
    }

    /// Puts sub-environment `i` in `state` with 0 elapsed steps and a fresh episode return
    /// (for tests); updates its rows of `observations()` and `final_observations()`.
    /// Panics if `i >= num_envs()`.
    pub fn set_state(&mut self, i: usize, state: [f64; 4]) {
        let o = self.envs[i].reset_to(state);
        self.obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(&o);
        self.final_obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(&o);
        self.returns[i] = 0.0;
    }
}
