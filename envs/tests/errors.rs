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

/// Every discrete env refuses actions outside `0..n` with the same message form as CartPole,
/// through its inherent step and the trait, and stays steppable.
#[test]
fn invalid_discrete_actions_of_every_discrete_env() {
    use proxima_envs::{Acrobot, MountainCar};
    let space3 = "Discrete(3) (an integer in 0..=2)";
    for a in [3, -1, i64::MAX, i64::MIN] {
        let mut acro = Acrobot::new();
        acro.reset(Some(0));
        let before = acro.state();
        let err = acro.step_discrete(a).unwrap_err();
        assert_eq!(
            err,
            EnvError::InvalidAction {
                env: "Acrobot-v1",
                action: a.to_string(),
                space: space3.into()
            }
        );
        assert_eq!(
            err.to_string(),
            format!("Acrobot-v1: invalid action {a}; the action space allows {space3}")
        );
        assert_eq!((acro.state(), acro.elapsed_steps()), (before, 0));
        assert!(acro.step_discrete(2).is_ok());

        let mut car = MountainCar::new();
        car.reset(Some(0));
        let before = car.state();
        let err = car.step(Action::Discrete(a)).unwrap_err();
        assert_eq!(
            err,
            EnvError::InvalidAction {
                env: "MountainCar-v0",
                action: a.to_string(),
                space: space3.into()
            }
        );
        assert_eq!((car.state(), car.elapsed_steps()), (before, 0));
        assert!(car.step_discrete(0).is_ok());
    }
    // A continuous action to a discrete env.
    let mut acro = make("Acrobot-v1").unwrap();
    acro.reset(Some(1));
    let err = acro.step(Action::Continuous(&[1.0])).unwrap_err();
    assert!(
        err.to_string().contains("continuous [1.0]") && err.to_string().contains("Discrete(3)"),
        "{err}"
    );
}

/// Box envs refuse out-of-bounds, non-finite and wrong-length actions and discrete ones; the
/// state is unchanged and the env still steps.
#[test]
fn invalid_continuous_actions() {
    let cases: [(&str, f32, &str); 2] = [
        (
            "MountainCarContinuous-v0",
            1.0,
            "Box(shape=(1,), low=[-1.0], high=[1.0])",
        ),
        (
            "Pendulum-v1",
            2.0,
            "Box(shape=(1,), low=[-2.0], high=[2.0])",
        ),
    ];
    for (id, high, space) in cases {
        let mut env = make(id).unwrap();
        let obs0 = env.reset(Some(3)).to_vec();
        let bad: Vec<Vec<f32>> = vec![
            vec![high * 1.01],
            vec![-high - 0.001],
            vec![f32::NAN],
            vec![f32::INFINITY],
            vec![f32::NEG_INFINITY],
            vec![],
            vec![0.0, 0.0],
        ];
        for a in &bad {
            let err = env.step(Action::Continuous(a)).unwrap_err();
            let EnvError::InvalidAction {
                env: eid,
                action,
                space: allowed,
            } = &err
            else {
                panic!("{id} {a:?}: expected InvalidAction, got {err:?}")
            };
            assert_eq!(*eid, id);
            assert_eq!(action, &format!("continuous {a:?}"));
            assert!(allowed.starts_with(space), "{allowed}");
            if a.len() != 1 {
                assert!(allowed.contains("an action of 1 component"), "{allowed}");
            }
            assert_eq!(
                err.to_string(),
                format!("{id}: invalid action continuous {a:?}; the action space allows {allowed}")
            );
        }
        let err = env.step(Action::Discrete(0)).unwrap_err();
        assert!(
            matches!(&err, EnvError::InvalidAction { action, .. } if action == "0"),
            "{err:?}"
        );
        // Nothing happened: a valid action now steps from the reset state.
        let mut fresh = make(id).unwrap();
        assert_eq!(fresh.reset(Some(3)), &obs0[..]);
        let a = env.step(Action::Continuous(&[high])).unwrap().obs.to_vec();
        let b = fresh
            .step(Action::Continuous(&[high]))
            .unwrap()
            .obs
            .to_vec();
        assert_eq!(a, b, "{id}");
        // The bounds themselves are in the space.
        assert!(env.step(Action::Continuous(&[-high])).is_ok());
    }
}

#[test]
fn unbounded_steps_refuse_only_non_finite_actions() {
    use proxima_envs::{ActionScalar, MountainCarContinuous, Pendulum};
    let mut mcc = MountainCarContinuous::new();
    mcc.reset(Some(0));
    let mut pen = Pendulum::new();
    pen.reset(Some(0));
    for a in [
        ActionScalar::F32(f32::NAN),
        ActionScalar::F64(f64::INFINITY),
        ActionScalar::PyFloat(f64::NEG_INFINITY),
    ] {
        assert!(matches!(
            mcc.step_unbounded(a),
            Err(EnvError::InvalidAction { .. })
        ));
        assert!(matches!(
            pen.step_unbounded(a),
            Err(EnvError::InvalidAction { .. })
        ));
    }
    assert_eq!((mcc.elapsed_steps(), pen.elapsed_steps()), (0, 0));
    assert!(mcc.step_unbounded(ActionScalar::PyFloat(3.0)).is_ok());
    assert!(pen.step_unbounded(ActionScalar::F32(-7.5)).is_ok());
    // And the checked ones refuse what the unbounded ones take.
    assert!(mcc.step_continuous(3.0).is_err() && pen.step_continuous(-7.5).is_err());
}

#[test]
fn every_env_needs_reset_before_and_after_its_episode() {
    for id in KNOWN_ENVS {
        let mut env = make(id).unwrap();
        let action = match env.spec().action_space {
            proxima_envs::Space::Discrete { .. } => Action::Discrete(0),
            proxima_envs::Space::Box { .. } => Action::Continuous(&[0.0]),
        };
        assert_eq!(
            env.step(action).unwrap_err(),
            EnvError::NeedsReset { env: id },
            "{id}"
        );
        env.reset(Some(0));
        let limit = env.spec().max_episode_steps;
        let mut steps = 0;
        loop {
            let r = env.step(action).unwrap();
            steps += 1;
            if r.terminated || r.truncated {
                assert!(steps <= limit);
                assert_eq!(r.truncated, steps == limit, "{id}");
                break;
            }
        }
        assert_eq!(
            env.step(action).unwrap_err(),
            EnvError::NeedsReset { env: id },
            "{id}"
        );
        env.reset(None);
        assert!(env.step(action).is_ok(), "{id}");
    }
}

#[test]
fn vec_env_refuses_the_other_action_kind_and_bad_continuous_actions() {
    let mut d = VecEnv::new("Acrobot-v1", 2).unwrap();
    d.reset(Some(0));
    let err = d.step_continuous(&[0.0, 0.0]).unwrap_err();
    assert!(
        err.to_string()
            .contains("discrete actions (VecEnv::step_discrete)"),
        "{err}"
    );
    let err = d.step_discrete(&[0, 3]).unwrap_err();
    assert!(err.to_string().contains("3 for env 1"), "{err}");

    let mut c = VecEnv::new("Pendulum-v1", 3).unwrap();
    assert!(matches!(
        c.step_continuous(&[0.0; 3]),
        Err(EnvError::NeedsReset { env: "Pendulum-v1" })
    ));
    c.reset(Some(9));
    let before = c.observations().to_vec();
    let err = c.step_discrete(&[0, 0, 0]).unwrap_err();
    assert!(
        err.to_string()
            .contains("continuous actions (VecEnv::step_continuous)"),
        "{err}"
    );
    let err = c.step_continuous(&[0.0, 2.5, f32::NAN]).unwrap_err();
    assert!(
        err.to_string().contains("continuous [2.5] for env 1"),
        "{err}"
    );
    let err = c.step_continuous(&[0.0, 1.0, f32::NAN]).unwrap_err();
    assert!(
        err.to_string().contains("continuous [NaN] for env 2"),
        "{err}"
    );
    let err = c.step_continuous(&[0.0, 1.0]).unwrap_err();
    assert!(
        err.to_string().contains("slice of 2 values")
            && err
                .to_string()
                .contains("exactly 3 values (3 envs x 1 per action"),
        "{err}"
    );
    assert_eq!(c.observations(), &before[..]);
    for i in 0..3 {
        assert_eq!(c.elapsed_steps(i), 0);
    }
    assert!(c.step_continuous(&[-2.0, 0.0, 2.0]).is_ok());
}
