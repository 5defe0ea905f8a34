//! Error cases: invalid actions, stepping a finished episode, unknown ids.

use proxima_envs::{make, Action, CartPole, Env, EnvError, VecEnv, KNOWN_ENVS};

fn live_env() -> CartPole {
    let mut env = CartPole::new();
    env.reset(Some(0));
    env
}

#[test]
fn invalid_discrete_actions() {
    for a in [2, -1, i64::MAX, i64::MIN] {
        let mut env = live_env();
        let before = env.state();
        let err = env.step_discrete(a).unwrap_err();
        match &err {
            EnvError::InvalidAction {
                env: id,
                action,
                space,
            } => {
                assert_eq!(*id, "CartPole-v1");
                assert_eq!(action, &a.to_string());
                assert_eq!(space, "Discrete(2) (an integer in 0..=1)");
            }
            other => panic!("expected InvalidAction, got {other:?}"),
        }
        assert_eq!(
            err.to_string(),
            format!("CartPole-v1: invalid action {a}; the action space allows Discrete(2) (an integer in 0..=1)")
        );
        // Nothing happened: the state is unchanged and the env still steps.
        assert_eq!(env.state(), before);
        assert_eq!(env.elapsed_steps(), 0);
        assert!(env.step_discrete(1).is_ok());
        // Same through the trait.
        assert!(matches!(
            env.step(Action::Discrete(a)),
            Err(EnvError::InvalidAction { .. })
        ));
    }
}

#[test]
fn continuous_action_to_cartpole() {
    let mut env = live_env();
    let err = env.step(Action::Continuous(&[0.5])).unwrap_err();
    assert!(matches!(err, EnvError::InvalidAction { .. }), "{err:?}");
    let msg = err.to_string();
    assert!(
        msg.contains("continuous [0.5]") && msg.contains("Discrete(2)"),
        "{msg}"
    );
    assert_eq!(env.elapsed_steps(), 0);
}

#[test]
fn step_after_termination_needs_reset() {
    let mut env = live_env();
    let mut steps = 0;
    // Always pushing right topples the pole within a few dozen steps.
    loop {
        let r = env.step(Action::Discrete(1)).unwrap();
        steps += 1;
        if r.terminated {
            assert!(!r.truncated);
            break;
        }
        assert!(steps < 500);
    }
    let err = env.step(Action::Discrete(0)).unwrap_err();
    assert_eq!(err, EnvError::NeedsReset { env: "CartPole-v1" });
    assert_eq!(
        err.to_string(),
        "CartPole-v1: step() called after the episode ended; call reset() first"
    );
    assert_eq!(env.step_discrete(1).unwrap_err(), err);
    env.reset(None);
    assert!(env.step_discrete(1).is_ok());
}

#[test]
fn step_before_first_reset() {
    let mut env = make("CartPole-v1").unwrap();
    assert!(matches!(
        env.step(Action::Discrete(0)),
        Err(EnvError::NeedsReset { .. })
    ));
    let mut v = VecEnv::new("CartPole-v1", 2).unwrap();
    assert!(matches!(
        v.step_discrete(&[0, 1]),
        Err(EnvError::NeedsReset { .. })
    ));
}

#[test]
fn unknown_env() {
    let err = make("Nope").err().unwrap();
    assert_eq!(err, EnvError::UnknownEnv { id: "Nope".into() });
    let msg = err.to_string();
    assert!(msg.contains("\"Nope\""), "{msg}");
    for id in KNOWN_ENVS {
        assert!(msg.contains(id), "{msg} should list {id}");
    }
    assert_eq!(VecEnv::new("Nope", 4).err().unwrap(), err);
}

#[test]
fn vec_env_invalid_actions_step_nothing() {
    let mut v = VecEnv::new("CartPole-v1", 3).unwrap();
    v.reset(Some(5));
    let before = v.observations().to_vec();
    let err = v.step_discrete(&[0, 2, 1]).unwrap_err();
    assert!(matches!(err, EnvError::InvalidAction { .. }));
    assert!(err.to_string().contains("2 for env 1"), "{err}");
    let err = v.step_discrete(&[0, 1]).unwrap_err();
    assert!(matches!(err, EnvError::InvalidAction { .. }));
    assert!(
        err.to_string().contains("slice of 2 actions")
            && err.to_string().contains("exactly 3 actions"),
        "{err}"
    );
    assert_eq!(v.observations(), &before[..]);
    for i in 0..3 {
        assert_eq!(v.env(i).elapsed_steps(), 0);
    }
}
