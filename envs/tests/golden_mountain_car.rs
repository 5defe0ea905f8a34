//! Golden tests of MountainCar-v0: the Gymnasium-recorded `MountainCar-v0-*.json` episodes,
//! one-step and full replay, bit-exact (shared checks in `golden_common/`; `$GOLDEN_DIR`
//! overrides the folder; no episode is a failure).

mod golden_common;

use golden_common::{Golden, GoldenAction, Outcome};
use proxima_envs::{EnvError, MountainCar};

fn array2(s: &[f64]) -> [f64; 2] {
    s.try_into().expect("MountainCar states have 2 components")
}

impl Golden for MountainCar {
    const ID: &'static str = MountainCar::ID;
    fn fresh() -> Self {
        MountainCar::new()
    }
    fn reset_to_initial(&mut self, state: &[f64]) -> Vec<f32> {
        self.reset_to(array2(state)).to_vec()
    }
    fn set_state_before(&mut self, state: &[f64], _t: u32) {
        self.reset_to(array2(state));
    }
    fn step_inherent(&mut self, action: &GoldenAction) -> Result<Outcome, EnvError> {
        let (o, r, te, tr) = self.step_discrete(action.discrete("MountainCar"))?;
        Ok((o.to_vec(), r, te, tr))
    }
    fn state(&self) -> Vec<f64> {
        MountainCar::state(self).to_vec()
    }
    fn elapsed_steps(&self) -> u32 {
        MountainCar::elapsed_steps(self)
    }
    fn needs_reset(&self) -> bool {
        MountainCar::needs_reset(self)
    }
}

#[test]
fn loader_fails_on_folder_without_episodes() {
    golden_common::check_loader_fails_without_episodes(MountainCar::ID);
}

#[test]
fn golden_files_are_sane() {
    golden_common::check_files_are_sane::<MountainCar>();
}

#[test]
fn golden_one_step_from_each_recorded_state() {
    golden_common::check_one_step::<MountainCar>();
}

#[test]
fn golden_full_replay() {
    golden_common::check_replay::<MountainCar>();
}
