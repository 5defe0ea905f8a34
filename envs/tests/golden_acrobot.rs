//! Golden tests of Acrobot-v1: the Gymnasium-recorded `Acrobot-v1-*.json` episodes, one-step
//! and full replay, bit-exact (shared checks in `golden_common/`; `$GOLDEN_DIR` overrides the
//! folder; no episode is a failure).

mod golden_common;

use golden_common::{recorded_f32, Golden, GoldenAction, Outcome};
use proxima_envs::{Acrobot, EnvError};

fn array4(s: &[f64]) -> [f64; 4] {
    s.try_into().expect("Acrobot states have 4 components")
}

impl Golden for Acrobot {
    const ID: &'static str = Acrobot::ID;
    fn fresh() -> Self {
        Acrobot::new()
    }
    /// Gymnasium's reset state is float32; its observation uses numpy's float32 cos/sin.
    fn reset_to_initial(&mut self, state: &[f64]) -> Vec<f32> {
        let s: [f32; 4] = recorded_f32(state, "Acrobot initial_state")
            .try_into()
            .unwrap();
        self.reset_to(s).to_vec()
    }
    fn set_state_before(&mut self, state: &[f64], t: u32) {
        if t == 1 {
            self.reset_to_initial(state);
        } else {
            self.set_state(array4(state));
        }
    }
    fn step_inherent(&mut self, action: &GoldenAction) -> Result<Outcome, EnvError> {
        let (o, r, te, tr) = self.step_discrete(action.discrete("Acrobot"))?;
        Ok((o.to_vec(), r, te, tr))
    }
    fn state(&self) -> Vec<f64> {
        Acrobot::state(self).to_vec()
    }
    fn elapsed_steps(&self) -> u32 {
        Acrobot::elapsed_steps(self)
    }
    fn needs_reset(&self) -> bool {
        Acrobot::needs_reset(self)
    }
}

#[test]
fn loader_fails_on_folder_without_episodes() {
    golden_common::check_loader_fails_without_episodes(Acrobot::ID);
}

#[test]
fn golden_files_are_sane() {
    golden_common::check_files_are_sane::<Acrobot>();
}

#[test]
fn golden_one_step_from_each_recorded_state() {
    golden_common::check_one_step::<Acrobot>();
}

#[test]
fn golden_full_replay() {
    golden_common::check_replay::<Acrobot>();
}
