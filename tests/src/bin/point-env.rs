//! A test environment with a continuous action, in the test code and not the registry: a
//! point on a line that must move to the origin. Registered at start, then every proxima
//! role is served by this one program (`point-env launch|learner|actor ...`), exactly as a
//! user's own environment is (README: "Your own environment").
//!
//! `Point-v0`: position `x` in `[-2, 2]`, starts uniform in `[-1, 1]`; the action `a` in
//! `[-1, 1]` moves it by `0.1 a` (clipped to the track); the reward is `-|x|` after the
//! move; episodes are cut after 50 steps (no termination). Moving at full speed toward 0
//! and stopping there returns about -1.5 on average; a random policy about -25. Solved at
//! -3.

use proxima_envs::{Action, Env, EnvError, EnvSpec, Space, StepResult};
use rand::{Rng, SeedableRng};
use std::sync::LazyLock;

const ID: &str = "Point-v0";
const MAX_STEPS: u32 = 50;

static SPEC: LazyLock<EnvSpec> = LazyLock::new(|| EnvSpec {
    id: ID,
    observation_space: Space::Box {
        low: vec![-2.0],
        high: vec![2.0],
    },
    action_space: Space::Box {
        low: vec![-1.0],
        high: vec![1.0],
    },
    max_episode_steps: MAX_STEPS,
    reward_threshold: -3.0,
    reward_range: (-2.0, 0.0),
    max_episode_return: 0.0,
});

struct Point {
    x: f32,
    obs: [f32; 1],
    elapsed: u32,
    needs_reset: bool,
    rng: rand::rngs::StdRng,
}

impl Env for Point {
    fn spec(&self) -> &EnvSpec {
        &SPEC
    }

    fn reset(&mut self, seed: Option<u64>) -> &[f32] {
        if let Some(s) = seed {
            self.rng = rand::rngs::StdRng::seed_from_u64(s);
        }
        self.x = self.rng.random_range(-1.0..1.0);
        self.obs = [self.x];
        self.elapsed = 0;
        self.needs_reset = false;
        &self.obs
    }

    fn step(&mut self, action: Action<'_>) -> Result<StepResult<'_>, EnvError> {
        if self.needs_reset {
            return Err(EnvError::NeedsReset { env: ID });
        }
        let a = match action {
            Action::Continuous([a]) if (-1.0..=1.0).contains(a) => *a,
            other => {
                return Err(EnvError::InvalidAction {
                    env: ID,
                    action: other.to_string(),
                    space: SPEC.action_space.to_string(),
                })
            }
        };
        self.x = (self.x + 0.1 * a).clamp(-2.0, 2.0);
        self.obs = [self.x];
        self.elapsed += 1;
        let truncated = self.elapsed >= MAX_STEPS;
        self.needs_reset = truncated;
        Ok(StepResult {
            obs: &self.obs,
            reward: -(self.x.abs() as f64),
            terminated: false,
            truncated,
        })
    }
}

fn main() {
    proxima_envs::register(ID, || {
        Box::new(Point {
            x: 0.0,
            obs: [0.0],
            elapsed: 0,
            needs_reset: true,
            rng: rand::rngs::StdRng::seed_from_u64(0),
        })
    })
    .expect("Point-v0 registers");
    proxima_app::main();
}
