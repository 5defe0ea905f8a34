//! The [`Env`] trait every environment implements, its step result and errors, and the
//! registry ([`make`], [`KNOWN_ENVS`]).

use crate::acrobot::Acrobot;
use crate::cartpole::CartPole;
use crate::mountain_car::MountainCar;
use crate::mountain_car_continuous::MountainCarContinuous;
use crate::pendulum::Pendulum;
use crate::space::Space;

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
    #[error("unknown environment id {id:?}; known ids: {}", KNOWN_ENVS.join(", "))]
    UnknownEnv { id: String },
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

/// Ids [`make`] and `VecEnv::new` accept.
pub const KNOWN_ENVS: &[&str] = &[
    CartPole::ID,
    Acrobot::ID,
    MountainCar::ID,
    MountainCarContinuous::ID,
    Pendulum::ID,
];

/// Creates the environment with Gymnasium id `id` (not yet reset: call `reset` first).
pub fn make(id: &str) -> Result<Box<dyn Env>, EnvError> {
    match id {
        CartPole::ID => Ok(Box::new(CartPole::new())),
        Acrobot::ID => Ok(Box::new(Acrobot::new())),
        MountainCar::ID => Ok(Box::new(MountainCar::new())),
        MountainCarContinuous::ID => Ok(Box::new(MountainCarContinuous::new())),
        Pendulum::ID => Ok(Box::new(Pendulum::new())),
        _ => Err(EnvError::UnknownEnv { id: id.to_owned() }),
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
