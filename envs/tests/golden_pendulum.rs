//! Golden tests of Pendulum-v1: the Gymnasium-recorded `Pendulum-v1-*.json` episodes,
//! one-step and full replay, bit-exact (shared checks in `golden_common/`; `$GOLDEN_DIR`
//! overrides the folder; no episode is a failure).
//!
//! The committed recordings give Gymnasium Python floats (an action list; numpy computes them
//! in float64). Every recorded action goes to `step_unbounded`, typed by the file's
//! `action_type`; in the replay, float32 torques of the space (recordings made with
//! `--action-type float32`) go through the `Env` trait instead.

mod golden_common;

use golden_common::{Golden, GoldenAction, Outcome};
use proxima_envs::{EnvError, Pendulum};

fn array2(s: &[f64]) -> [f64; 2] {
    s.try_into().expect("Pendulum states have 2 components")
}

impl Golden for Pendulum {
    const ID: &'static str = Pendulum::ID;
    fn fresh() -> Self {
        Pendulum::new()
    }
    fn reset_to_initial(&mut self, state: &[f64]) -> Vec<f32> {
        self.reset_to(array2(state)).to_vec()
    }
    fn set_state_before(&mut self, state: &[f64], _t: u32) {
        self.reset_to(array2(state));
    }
    fn step_inherent(&mut self, action: &GoldenAction) -> Result<Outcome, EnvError> {
        let (o, r, te, tr) = Pendulum::step_unbounded(self, action.scalar("Pendulum"))?;
        Ok((o.to_vec(), r, te, tr))
    }
    fn state(&self) -> Vec<f64> {
        Pendulum::state(self).to_vec()
    }
    fn elapsed_steps(&self) -> u32 {
        Pendulum::elapsed_steps(self)
    }
    fn needs_reset(&self) -> bool {
        Pendulum::needs_reset(self)
    }
}

#[test]
fn loader_fails_on_folder_without_episodes() {
    golden_common::check_loader_fails_without_episodes(Pendulum::ID);
}

#[test]
fn golden_files_are_sane() {
    golden_common::check_files_are_sane::<Pendulum>();
}

#[test]
fn golden_one_step_from_each_recorded_state() {
    golden_common::check_one_step::<Pendulum>();
}

#[test]
fn golden_full_replay() {
    golden_common::check_replay::<Pendulum>();
}
