//! A user's own environment trained by proxima, without editing proxima's crates.
//!
//! `Corridor-v0`: a walker on cells 0..=9 of a corridor starts on one of the cells 0..=3 and
//! must reach cell 9. Actions: 0 steps left, 1 steps right (a wall stops it at 0). Each step
//! costs -1; reaching cell 9 ends the episode (terminated), 100 steps cut it (truncated).
//! The observation is the position scaled to [0, 1] and a constant 1. Walking straight
//! right returns -6 to -9; a random walker about -70. Solved at -10.
//!
//! The program registers the environment, then hands over to proxima's roles:
//! `custom-env launch --actors 2 --env-id Corridor-v0` trains it with the real learner and
//! actors (started as `custom-env learner ...` and `custom-env actor ...`).

use proxima_envs::{Action, Env, EnvError, EnvSpec, Space, StepResult};
use rand::{Rng, SeedableRng};
use std::sync::LazyLock;

const ID: &str = "Corridor-v0";
const LENGTH: u32 = 10;
const MAX_STEPS: u32 = 100;

static SPEC: LazyLock<EnvSpec> = LazyLock::new(|| EnvSpec {
    id: ID,
    observation_space: Space::Box {
        low: vec![0.0, 1.0],
        high: vec![1.0, 1.0],
    },
    action_space: Space::Discrete { n: 2 },
    max_episode_steps: MAX_STEPS,
    reward_threshold: -10.0,
    // What one step can give, and the best an episode can return (the learner checks
    // rollouts against the first and bounds early-stopped evaluations with the second).
    reward_range: (-1.0, -1.0),
    max_episode_return: -1.0,
});

struct Corridor {
    cell: u32,
    obs: [f32; 2],
    elapsed: u32,
    needs_reset: bool,
    rng: rand::rngs::StdRng,
}

impl Corridor {
    fn new() -> Self {
        Self {
            cell: 0,
            obs: [0.0, 1.0],
            elapsed: 0,
            needs_reset: true,
            rng: rand::rngs::StdRng::seed_from_u64(0),
        }
    }

    fn observe(&mut self) -> &[f32] {
        self.obs = [self.cell as f32 / (LENGTH - 1) as f32, 1.0];
        &self.obs
    }
}

impl Env for Corridor {
    fn spec(&self) -> &EnvSpec {
        &SPEC
    }

    fn reset(&mut self, seed: Option<u64>) -> &[f32] {
        if let Some(s) = seed {
            self.rng = rand::rngs::StdRng::seed_from_u64(s);
        }
        self.cell = self.rng.random_range(0..=3);
        self.elapsed = 0;
        self.needs_reset = false;
        self.observe()
    }

    fn step(&mut self, action: Action<'_>) -> Result<StepResult<'_>, EnvError> {
        if self.needs_reset {
            return Err(EnvError::NeedsReset { env: ID });
        }
        match action {
            Action::Discrete(0) => self.cell = self.cell.saturating_sub(1),
            Action::Discrete(1) => self.cell += 1,
            other => {
                return Err(EnvError::InvalidAction {
                    env: ID,
                    action: other.to_string(),
                    space: SPEC.action_space.to_string(),
                })
            }
        }
        self.elapsed += 1;
        let terminated = self.cell == LENGTH - 1;
        let truncated = self.elapsed >= MAX_STEPS;
        self.needs_reset = terminated || truncated;
        Ok(StepResult {
            obs: self.observe(),
            reward: -1.0,
            terminated,
            truncated,
        })
    }
}

fn main() {
    if let Err(e) = proxima_envs::register(ID, || Box::new(Corridor::new())) {
        eprintln!("custom-env: error: {e}");
        std::process::exit(1);
    }
    proxima_app::main();
}
