//! Golden tests of MountainCarContinuous-v0: the Gymnasium-recorded
//! `MountainCarContinuous-v0-*.json` episodes, one-step and full replay, bit-exact (shared
//! checks in `golden_common/`; `$GOLDEN_DIR` overrides the folder; no episode is a failure).
//!
//! The committed recordings give Gymnasium Python floats (an action list), up to +-1.5, outside
//! the action space `Box([-1], [1])`: Gymnasium's `step` clips the force and charges the action
//! as given. Every recorded action goes to `step_unbounded`, typed by the file's
//! `action_type`; in the replay, float32 actions of the space (recordings made with
//! `--action-type float32`) go through the `Env` trait instead, and the trait must refuse
//! float32 actions outside it.

mod golden_common;

use golden_common::{recorded_f32, Golden, GoldenAction, Outcome};
use proxima_envs::{EnvError, MountainCarContinuous};

fn array2(s: &[f64]) -> [f64; 2] {
    s.try_into()
        .expect("MountainCarContinuous states have 2 components")
}

impl Golden for MountainCarContinuous {
    const ID: &'static str = MountainCarContinuous::ID;
    fn fresh() -> Self {
        MountainCarContinuous::new()
    }
    /// Gymnasium's reset state is float64.
    fn reset_to_initial(&mut self, state: &[f64]) -> Vec<f32> {
        self.reset_to(array2(state)).to_vec()
    }
    /// The state after a step is float32.
    fn set_state_before(&mut self, state: &[f64], t: u32) {
        if t == 1 {
            self.reset_to(array2(state));
        } else {
            let s = recorded_f32(state, "MountainCarContinuous state_before");
            self.set_state([s[0], s[1]]);
        }
    }
    fn step_inherent(&mut self, action: &GoldenAction) -> Result<Outcome, EnvError> {
        let (o, r, te, tr) =
            MountainCarContinuous::step_unbounded(self, action.scalar("MountainCarContinuous"))?;
        Ok((o.to_vec(), r, te, tr))
    }
    fn state(&self) -> Vec<f64> {
        MountainCarContinuous::state(self).to_vec()
    }
    fn elapsed_steps(&self) -> u32 {
        MountainCarContinuous::elapsed_steps(self)
    }
    fn needs_reset(&self) -> bool {
        MountainCarContinuous::needs_reset(self)
    }
}

#[test]
fn loader_fails_on_folder_without_episodes() {
    golden_common::check_loader_fails_without_episodes(MountainCarContinuous::ID);
}

#[test]
fn golden_files_are_sane() {
    golden_common::check_files_are_sane::<MountainCarContinuous>();
}

#[test]
fn golden_one_step_from_each_recorded_state() {
    golden_common::check_one_step::<MountainCarContinuous>();
}

#[test]
fn golden_full_replay() {
    golden_common::check_replay::<MountainCarContinuous>();
}
