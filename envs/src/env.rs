//! The [`Env`] trait every environment implements, its step result and errors, and the
//! registry: the built-in environments ([`KNOWN_ENVS`]) and those a program registers at
//! run time ([`register`]), both made by [`make`].

use crate::acrobot::Acrobot;
use crate::cartpole::CartPole;
use crate::mountain_car::MountainCar;
use crate::mountain_car_continuous::MountainCarContinuous;
use crate::pendulum::Pendulum;
use crate::space::Space;
use std::sync::{Arc, RwLock};

/// Static description of an environment (Gymnasium's `EnvSpec` plus its spaces).
#[derive(Clone, Debug, PartialEq)]
pub struct EnvSpec {
    /// Gymnasium id, e.g. `"CartPole-v1"`.
    pub id: &'static str,
    pub observation_space: Space,
    pub action_space: Space,
    /// The `TimeLimit`: `truncated` is reported at this elapsed step.
    pub max_episode_steps: u32,
    /// Average return over 100 episodes at which the task counts as solved.
    pub reward_threshold: f64,
    /// Lowest and highest reward one step can give (what the environment's formula allows;
    /// the learner rejects rollouts with rewards outside it).
    pub reward_range: (f64, f64),
    /// Highest return one episode can reach (bounds early-stopped evaluations).
    pub max_episode_return: f64,
}

/// What can go wrong when driving an environment. Messages say what was wrong and what
/// is allowed.
#[derive(thiserror::Error, Debug, Clone, PartialEq)]
pub enum EnvError {
    /// The action is not an element of the action space (`space` is its description).
    #[error("{env}: invalid action {action}; the action space allows {space}")]
    InvalidAction {
        env: &'static str,
        action: String,
        space: String,
    },
    /// `step` was called after `terminated` or `truncated` (or before the first reset).
    #[error("{env}: step() called after the episode ended; call reset() first")]
    NeedsReset { env: &'static str },
    /// [`make`] (or `VecEnv::new`) was given an id it does not know.
    #[error("unknown environment id {id:?}; known ids: {}", known_envs().join(", "))]
    UnknownEnv { id: String },
    /// [`register`] was given an id that is taken.
    #[error("an environment {id:?} exists already; register yours under another id")]
    AlreadyRegistered { id: String },
    /// [`register`] was given an environment proxima cannot train.
    #[error("environment {id:?} cannot be registered: {problem}")]
    BadSpec { id: String, problem: String },
}

/// What one step returns. `obs` borrows the environment's observation buffer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepResult<'a> {
    pub obs: &'a [f32],
    /// float64, as Gymnasium's rewards are: Pendulum's and MountainCarContinuous's are
    /// arbitrary float64 values that a float32 could not hold exactly (CartPole's, Acrobot's
    /// and MountainCar's are small integers, exact either way).
    pub reward: f64,
    /// The episode reached a terminal state of the MDP.
    pub terminated: bool,
    /// The episode was cut by the time limit (may be true together with `terminated`).
    pub truncated: bool,
}

/// A single environment, Gymnasium semantics (`TimeLimit` included).
pub trait Env: Send {
    fn spec(&self) -> &EnvSpec;
    /// Gymnasium's reset: Some(seed) reseeds this env's own rand generator
    /// (StdRng::seed_from_u64); None continues it. Returns the first observation.
    fn reset(&mut self, seed: Option<u64>) -> &[f32];
    /// Advances one step. Errors: [`EnvError::InvalidAction`] for an action outside the
    /// action space (or of the wrong kind), [`EnvError::NeedsReset`] after the episode ended.
    fn step(&mut self, action: crate::Action<'_>) -> Result<StepResult<'_>, EnvError>;
}

/// Ids of the environments this crate implements; [`known_envs`] adds those registered at
/// run time.
pub const KNOWN_ENVS: &[&str] = &[
    CartPole::ID,
    Acrobot::ID,
    MountainCar::ID,
    MountainCarContinuous::ID,
    Pendulum::ID,
];

/// What [`register`] stores: a constructor of fresh (un-reset) environments.
pub type EnvFactory = Arc<dyn Fn() -> Box<dyn Env> + Send + Sync>;

static REGISTRY: RwLock<Vec<(&'static str, EnvFactory)>> = RwLock::new(Vec::new());

/// Registers a user's environment under `id`, so that [`make`], `VecEnv::new`, the
/// collector, evaluation and every role find it by name, as they find the built-in ones.
/// A program that trains its own environment calls this before handing over to proxima's
/// roles (see the README, "Your own environment"). Errors: [`EnvError::AlreadyRegistered`]
/// for an id that is taken (built-in or registered before), [`EnvError::BadSpec`] when the
/// factory's environment reports another id or spaces that proxima cannot train.
pub fn register(
    id: &'static str,
    factory: impl Fn() -> Box<dyn Env> + Send + Sync + 'static,
) -> Result<(), EnvError> {
    if is_known(id) {
        return Err(EnvError::AlreadyRegistered { id: id.to_owned() });
    }
    let probe = factory();
    let spec = probe.spec();
    if spec.id != id {
        return Err(EnvError::BadSpec {
            id: id.to_owned(),
            problem: format!("its EnvSpec says id {:?}", spec.id),
        });
    }
    let problem = match (&spec.observation_space, &spec.action_space) {
        (Space::Discrete { .. }, _) => Some("observations must be a Box".to_string()),
        (Space::Box { low, .. }, _) if low.is_empty() => {
            Some("the observation Box is empty".into())
        }
        (_, Space::Discrete { n }) if *n < 2 => {
            Some(format!("Discrete({n}) has fewer than 2 actions"))
        }
        (_, Space::Box { low, high }) if low.is_empty() || low.len() != high.len() => {
            Some("the action Box needs as many low as high bounds, at least one".into())
        }
        _ if spec.max_episode_steps == 0 => Some("max_episode_steps must be at least 1".into()),
        _ => None,
    };
    if let Some(problem) = problem {
        return Err(EnvError::BadSpec {
            id: id.to_owned(),
            problem,
        });
    }
    REGISTRY
        .write()
        .unwrap_or_else(|e| e.into_inner())
        .push((id, Arc::new(factory)));
    Ok(())
}

/// Whether `id` is a built-in or registered environment.
pub fn is_known(id: &str) -> bool {
    KNOWN_ENVS.contains(&id) || registered(id).is_some()
}

/// Every id [`make`] accepts: the built-in ones, then those registered, in order.
pub fn known_envs() -> Vec<String> {
    let registry = REGISTRY.read().unwrap_or_else(|e| e.into_inner());
    KNOWN_ENVS
        .iter()
        .copied()
        .chain(registry.iter().map(|(id, _)| *id))
        .map(str::to_owned)
        .collect()
}

/// The factory registered under `id`.
pub(crate) fn registered(id: &str) -> Option<EnvFactory> {
    let registry = REGISTRY.read().unwrap_or_else(|e| e.into_inner());
    registry
        .iter()
        .find(|(known, _)| *known == id)
        .map(|(_, f)| f.clone())
}

/// Creates the environment with id `id` (not yet reset: call `reset` first).
pub fn make(id: &str) -> Result<Box<dyn Env>, EnvError> {
    match id {
        CartPole::ID => Ok(Box::new(CartPole::new())),
        Acrobot::ID => Ok(Box::new(Acrobot::new())),
        MountainCar::ID => Ok(Box::new(MountainCar::new())),
        MountainCarContinuous::ID => Ok(Box::new(MountainCarContinuous::new())),
        Pendulum::ID => Ok(Box::new(Pendulum::new())),
        _ => match registered(id) {
            Some(factory) => Ok(factory()),
            None => Err(EnvError::UnknownEnv { id: id.to_owned() }),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn make_known_and_unknown() {
        for id in KNOWN_ENVS {
            assert_eq!(make(id).unwrap().spec().id, *id);
        }
        let err = make("Nope").err().unwrap();
        assert_eq!(err, EnvError::UnknownEnv { id: "Nope".into() });
        assert_eq!(
            err.to_string(),
            "unknown environment id \"Nope\"; known ids: CartPole-v1, Acrobot-v1, MountainCar-v0, \
             MountainCarContinuous-v0, Pendulum-v1"
        );
    }
}
