//! One greedy episode of any of the five environments, played with the typed environments
//! (so every state is the exact float64 one, the last included), recorded for the GIF.

use anyhow::{bail, Result};
use proxima_envs::{Acrobot, CartPole, MountainCar, MountainCarContinuous, Pendulum, Space};
use proxima_learner::Policy;
use proxima_rollout::actions::clip_to_box;

/// A played episode: the reset state, then the state after each step, and the action each
/// step was taken with (as the environment got it: the index, or the clipped components).
#[derive(Debug, Clone)]
pub struct Episode {
    pub env_id: String,
    /// `states[0]` is the reset state, `states[k]` the state after step `k`.
    pub states: Vec<Vec<f64>>,
    /// `actions[k]` took `states[k]` to `states[k + 1]`.
    pub actions: Vec<Vec<f32>>,
    /// Sum of the rewards (float64, accumulated as `VecEnv` does).
    pub episode_return: f64,
}

impl Episode {
    /// Steps taken.
    pub fn len(&self) -> usize {
        self.states.len().saturating_sub(1)
    }

    /// An episode of the given states with zero actions (for tests of the drawing).
    #[cfg(test)]
    pub fn from_states(env_id: &str, states: Vec<Vec<f64>>) -> Self {
        let n = states.len().saturating_sub(1);
        Self {
            env_id: env_id.to_owned(),
            states,
            actions: vec![vec![0.0]; n],
            episode_return: 0.0,
        }
    }
}

/// The typed environment behind one episode.
enum Sim {
    CartPole(CartPole),
    Acrobot(Acrobot),
    MountainCar(MountainCar),
    MountainCarContinuous(MountainCarContinuous),
    Pendulum(Pendulum),
}

impl Sim {
    fn new(env_id: &str) -> Result<Self> {
        Ok(match env_id {
            CartPole::ID => Self::CartPole(CartPole::new()),
            Acrobot::ID => Self::Acrobot(Acrobot::new()),
            MountainCar::ID => Self::MountainCar(MountainCar::new()),
            MountainCarContinuous::ID => Self::MountainCarContinuous(MountainCarContinuous::new()),
            Pendulum::ID => Self::Pendulum(Pendulum::new()),
            other => bail!(
                "--gif draws {}, {}, {}, {} and {}; {other} is not one of them",
                CartPole::ID,
                Acrobot::ID,
                MountainCar::ID,
                MountainCarContinuous::ID,
                Pendulum::ID
            ),
        })
    }

    fn action_space(&self) -> &'static Space {
        match self {
            Self::CartPole(_) => &CartPole::spec_static().action_space,
            Self::Acrobot(_) => &Acrobot::spec_static().action_space,
            Self::MountainCar(_) => &MountainCar::spec_static().action_space,
            Self::MountainCarContinuous(_) => &MountainCarContinuous::spec_static().action_space,
            Self::Pendulum(_) => &Pendulum::spec_static().action_space,
        }
    }

    fn reset(&mut self, seed: u64) -> Vec<f32> {
        let s = Some(seed);
        match self {
            Self::CartPole(e) => e.reset_array(s).to_vec(),
            Self::Acrobot(e) => e.reset_array(s).to_vec(),
            Self::MountainCar(e) => e.reset_array(s).to_vec(),
            Self::MountainCarContinuous(e) => e.reset_array(s).to_vec(),
            Self::Pendulum(e) => e.reset_array(s).to_vec(),
        }
    }

    fn state(&self) -> Vec<f64> {
        match self {
            Self::CartPole(e) => e.state().to_vec(),
            Self::Acrobot(e) => e.state().to_vec(),
            Self::MountainCar(e) => e.state().to_vec(),
            Self::MountainCarContinuous(e) => e.state().to_vec(),
            Self::Pendulum(e) => e.state().to_vec(),
        }
    }

    /// One step with `action` as the environment takes it (an index as f32, or a component
    /// already clipped to the box): `(obs, reward, done)`.
    fn step(&mut self, action: &[f32]) -> Result<(Vec<f32>, f64, bool)> {
        let i = action[0] as i64;
        let u = action[0];
        let (obs, reward, done) = match self {
            Self::CartPole(e) => {
                let (o, r, t, tr) = e.step_discrete(i)?;
                (o.to_vec(), r as f64, t || tr)
            }
            Self::Acrobot(e) => {
                let (o, r, t, tr) = e.step_discrete(i)?;
                (o.to_vec(), r, t || tr)
            }
            Self::MountainCar(e) => {
                let (o, r, t, tr) = e.step_discrete(i)?;
                (o.to_vec(), r, t || tr)
            }
            Self::MountainCarContinuous(e) => {
                let (o, r, t, tr) = e.step_continuous(u)?;
                (o.to_vec(), r, t || tr)
            }
            Self::Pendulum(e) => {
                let (o, r, t, tr) = e.step_continuous(u)?;
                (o.to_vec(), r, t || tr)
            }
        };
        Ok((obs, reward, done))
    }
}

/// One greedy episode of `env_id` seeded with `seed` (the evaluation's episode 0 when `seed`
/// is its `--seed`): the most probable action, or the Gaussian's mean clipped to the box,
/// as [`proxima_learner::evaluate::evaluate_greedy`] plays them.
pub fn play_greedy(policy: &Policy, env_id: &str, seed: u64) -> Result<Episode> {
    let mut sim = Sim::new(env_id)?;
    let dist = policy.arch().action;
    let space = sim.action_space();
    proxima_rollout::ActionStepper::new(dist, space, 1).map_err(anyhow::Error::msg)?;
    let mut obs = sim.reset(seed);
    let mut episode = Episode {
        env_id: env_id.to_owned(),
        states: vec![sim.state()],
        actions: Vec::new(),
        episode_return: 0.0,
    };
    let mut params = vec![0f32; dist.param_dim()];
    let mut greedy = vec![0f32; dist.action_dim()];
    let mut value = [0f32];
    loop {
        policy.infer_host(&obs, 1, false, &mut params, &mut value)?;
        dist.greedy(&params, &mut greedy);
        let action = match space {
            Space::Box { low, high } => {
                let mut clipped = vec![0f32; greedy.len()];
                clip_to_box(&greedy, low, high, &mut clipped);
                clipped
            }
            Space::Discrete { .. } => greedy.clone(),
        };
        let (next, reward, done) = sim.step(&action)?;
        episode.episode_return += reward;
        episode.states.push(sim.state());
        episode.actions.push(action);
        obs = next;
        if done {
            return Ok(episode);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proxima_learner::evaluate::evaluate_greedy;
    use proxima_learner::PpoConfig;
    use proxima_rollout::distribution_for;
    use tch::Device;

    /// For every environment, the recorded episode is the evaluation's episode 0: the same
    /// return bit for bit (an untrained policy of the environment's preset, normalisation
    /// included where the preset has it).
    #[test]
    fn the_gif_episode_is_the_evaluations_first() {
        for id in proxima_envs::KNOWN_ENVS {
            let env = proxima_envs::VecEnv::new(id, 1).unwrap();
            let config = PpoConfig::preset_for(proxima_learner::Preset::Fast, id);
            let arch =
                config.policy_arch(env.obs_dim(), distribution_for(&env.spec().action_space));
            tch::manual_seed(7);
            let mut policy = Policy::new(&arch, Device::Cpu).unwrap();
            // Statistics that change the observations, where the policy normalises them.
            if let Some(i) = arch.layer_indices().obs_rms {
                let layout = arch.layout();
                let mut flat = policy.to_flat_vec().unwrap();
                let (mean, var) = (&layout[i], &layout[i + 1]);
                flat[mean.offset..mean.offset + mean.len].fill(0.1);
                flat[var.offset..var.offset + var.len].fill(2.0);
                policy.load_flat(&flat).unwrap();
            }
            for seed in [0, 5] {
                let ep = play_greedy(&policy, id, seed).unwrap();
                let eval = evaluate_greedy(&policy, id, 1, seed, None).unwrap();
                assert_eq!(ep.episode_return, eval.returns[0], "{id} seed {seed}");
                assert_eq!(ep.states.len(), ep.actions.len() + 1);
                assert!(ep.len() >= 1);
            }
        }
    }

    #[test]
    fn unknown_environments_are_refused() {
        let e = Sim::new("Hopper-v5").err().unwrap().to_string();
        assert!(e.contains("not one of them"), "{e}");
    }
}
