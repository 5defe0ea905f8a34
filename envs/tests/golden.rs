//! Golden tests of CartPole-v1: replay the Gymnasium-recorded `CartPole-v1-*.json` episodes
//! (format in `envs/golden/README.md`) and require bit-exact equality. Loading and the checks
//! are shared with the other environments' golden tests (`golden_common/`).
//!
//! Folder: `$GOLDEN_DIR` if set, else `envs/golden/` of this repository. A folder without
//! any CartPole-v1 episode is a failure, not a skip.

mod golden_common;

use golden_common::{Golden, GoldenAction, Outcome};
use proxima_envs::{CartPole, EnvError};

fn array4(s: &[f64]) -> [f64; 4] {
    s.try_into().expect("CartPole states have 4 components")
}

impl Golden for CartPole {
    const ID: &'static str = CartPole::ID;
    fn fresh() -> Self {
        CartPole::new()
    }
    fn reset_to_initial(&mut self, state: &[f64]) -> Vec<f32> {
        let obs = self.reset_to(array4(state));
        // The observation is the state cast to f32.
        assert_eq!(obs, array4(state).map(|x| x as f32));
        obs.to_vec()
    }
    fn set_state_before(&mut self, state: &[f64], _t: u32) {
        self.reset_to(array4(state));
    }
    fn step_inherent(&mut self, action: &GoldenAction) -> Result<Outcome, EnvError> {
        let (o, r, te, tr) = self.step_discrete(action.discrete("CartPole"))?;
        Ok((o.to_vec(), r as f64, te, tr))
    }
    fn state(&self) -> Vec<f64> {
        CartPole::state(self).to_vec()
    }
    fn elapsed_steps(&self) -> u32 {
        CartPole::elapsed_steps(self)
    }
    fn needs_reset(&self) -> bool {
        CartPole::needs_reset(self)
    }
}

#[test]
fn loader_fails_on_folder_without_episodes() {
    golden_common::check_loader_fails_without_episodes(CartPole::ID);
}

#[test]
fn golden_files_are_sane() {
    golden_common::check_files_are_sane::<CartPole>();
}

#[test]
fn golden_one_step_from_each_recorded_state() {
    golden_common::check_one_step::<CartPole>();
}

#[test]
fn golden_full_replay() {
    golden_common::check_replay::<CartPole>();
}
