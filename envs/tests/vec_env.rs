//! VecEnv: automatic reset, final observations, truncation at 500, episode statistics,
//! equivalence with E single envs.

use proxima_envs::{CartPole, Env, EpisodeStats, VecEnv};

/// Keeps the pole up (and the cart near the centre) for well over 500 steps.
fn balance(obs: &[f32]) -> i64 {
    let (x, x_dot, theta, theta_dot) = (obs[0], obs[1], obs[2], obs[3]);
    (0.1 * x + 0.5 * x_dot + 10.0 * theta + 2.0 * theta_dot > 0.0) as i64
}

struct XorShift(u64);
impl XorShift {
    fn bit(&mut self) -> i64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 32 & 1) as i64
    }
}

#[test]
fn shapes_and_reset() {
    let mut v = VecEnv::new("CartPole-v1", 5).unwrap();
    assert_eq!((v.num_envs(), v.obs_dim()), (5, 4));
    assert_eq!(v.spec().id, "CartPole-v1");
    let obs = v.reset(Some(10)).to_vec();
    assert_eq!(obs.len(), 20);
    for i in 0..5 {
        let mut single = CartPole::new();
        assert_eq!(
            &obs[i * 4..i * 4 + 4],
            single.reset(Some(10 + i as u64)),
            "env {i}"
        );
    }
    assert_eq!(v.final_observations(), &obs[..]);
    assert_eq!(
        (v.rewards().len(), v.terminated().len(), v.truncated().len()),
        (5, 5, 5)
    );
    assert!(v.finished_episodes().is_empty());
    // wrapping_add at the top of the range.
    v.reset(Some(u64::MAX));
    let mut single = CartPole::new();
    assert_eq!(&v.observations()[4..8], single.reset(Some(0)));
}

#[test]
fn auto_reset_after_termination() {
    let mut v = VecEnv::new("CartPole-v1", 3).unwrap();
    v.reset(Some(0));
    v.set_state(1, [2.39, 5.0, 0.0, 0.0]); // leaves the track on the next step
    let mut expect = CartPole::new();
    expect.reset_to([2.39, 5.0, 0.0, 0.0]);
    let (last_obs, ..) = expect.step_discrete(1).unwrap();
    v.step_discrete(&[0, 1, 0]).unwrap();
    assert_eq!(v.terminated(), &[false, true, false]);
    assert_eq!(v.truncated(), &[false, false, false]);
    assert_eq!(v.rewards(), &[1.0, 1.0, 1.0]);
    assert_eq!(&v.final_observations()[4..8], &last_obs[..]);
    assert!(last_obs[0] > 2.4);
    // Row 1 is a fresh episode's first observation.
    let row: Vec<f32> = v.observations()[4..8].to_vec();
    assert!(row.iter().all(|x| x.abs() <= 0.05), "{row:?}");
    assert_eq!(v.env(1).elapsed_steps(), 0);
    assert_eq!(row, v.env(1).state().map(|x| x as f32).to_vec());
    // Where nothing ended, final observations equal the observations.
    assert_eq!(&v.final_observations()[0..4], &v.observations()[0..4]);
    assert_eq!(
        v.finished_episodes(),
        &[EpisodeStats {
            env_index: 1,
            episode_return: 1.0,
            length: 1
        }]
    );
    // The next step is ordinary again.
    v.step_discrete(&[0, 0, 0]).unwrap();
    assert!(v.finished_episodes().is_empty());
    assert_eq!(v.terminated(), &[false, false, false]);
    assert_eq!(v.env(1).elapsed_steps(), 1);
}

#[test]
fn truncation_at_exactly_500_keeps_final_observation() {
    let mut v = VecEnv::new("CartPole-v1", 2).unwrap();
    v.reset(Some(3));
    let mut actions = [0i64; 2];
    for t in 1..=500u32 {
        let obs = v.observations().to_vec();
        actions[0] = balance(&obs[0..4]);
        actions[1] = balance(&obs[4..8]);
        let state_before = v.env(0).state();
        v.step_discrete(&actions).unwrap();
        if t < 500 {
            assert_eq!(
                v.terminated(),
                &[false, false],
                "the heuristic dropped the pole at t={t}"
            );
            assert_eq!(v.truncated(), &[false, false], "truncated early at t={t}");
            assert!(v.finished_episodes().is_empty());
            assert_eq!(v.env(0).elapsed_steps(), t);
        } else {
            assert_eq!(v.truncated(), &[true, true]);
            assert_eq!(v.terminated(), &[false, false]);
            let mut stats = v.finished_episodes().to_vec();
            stats.sort_by_key(|s| s.env_index);
            assert_eq!(
                stats,
                [0, 1]
                    .map(|i| EpisodeStats {
                        env_index: i,
                        episode_return: 500.0,
                        length: 500
                    })
                    .to_vec()
            );
            // final_observations is the 500th observation, not the reset one.
            let mut expect = CartPole::new();
            expect.reset_to(state_before);
            let (last, ..) = expect.step_discrete(actions[0]).unwrap();
            assert_eq!(&v.final_observations()[0..4], &last[..]);
            assert_ne!(&v.observations()[0..4], &last[..]);
            assert_eq!(v.env(0).elapsed_steps(), 0);
        }
    }
}

#[test]
fn vec_env_equals_single_envs() {
    const E: usize = 8;
    let seed = 42;
    let mut v = VecEnv::new("CartPole-v1", E).unwrap();
    let mut singles: Vec<CartPole> = (0..E).map(|_| CartPole::new()).collect();
    let obs0 = v.reset(Some(seed)).to_vec();
    for (i, s) in singles.iter_mut().enumerate() {
        assert_eq!(&obs0[i * 4..i * 4 + 4], s.reset(Some(seed + i as u64)));
    }
    let mut returns = [0.0f64; E];
    let mut rng = XorShift(0x1234_5678_9abc_def1);
    let mut actions = [0i64; E];
    let mut episodes = 0;
    let mut truncations = 0;
    for step in 0..5000 {
        // Half the envs balance (long episodes, truncations), half act randomly.
        for (i, (a, o)) in actions
            .iter_mut()
            .zip(v.observations().chunks_exact(4))
            .enumerate()
        {
            *a = if i % 2 == 0 { balance(o) } else { rng.bit() };
        }
        v.step_discrete(&actions).unwrap();
        let mut expect_finished = vec![];
        for (i, s) in singles.iter_mut().enumerate() {
            let (o, r, te, tr) = s.step_discrete(actions[i]).unwrap();
            returns[i] += r as f64;
            assert_eq!(v.rewards()[i], r, "step {step} env {i}");
            assert_eq!(v.terminated()[i], te, "step {step} env {i}");
            assert_eq!(v.truncated()[i], tr, "step {step} env {i}");
            assert_eq!(
                &v.final_observations()[i * 4..i * 4 + 4],
                &o[..],
                "step {step} env {i}"
            );
            if te || tr {
                expect_finished.push(EpisodeStats {
                    env_index: i,
                    episode_return: returns[i],
                    length: s.elapsed_steps(),
                });
                returns[i] = 0.0;
                s.reset(None);
                truncations += tr as usize;
            }
            assert_eq!(
                &v.observations()[i * 4..i * 4 + 4],
                &s.observation()[..],
                "step {step} env {i}"
            );
            assert_eq!(v.env(i).state(), s.state());
        }
        episodes += expect_finished.len();
        assert_eq!(v.finished_episodes(), &expect_finished[..], "step {step}");
    }
    assert!(episodes > 50, "{episodes} episodes");
    assert!(truncations > 0, "no truncated episode");
}

#[test]
fn episode_stats_lengths_and_returns() {
    let mut v = VecEnv::new("CartPole-v1", 4).unwrap();
    v.reset(Some(0));
    let mut lengths = [0u32; 4];
    let mut rng = XorShift(99);
    let mut n = 0;
    for _ in 0..3000 {
        let a: Vec<i64> = (0..4).map(|_| rng.bit()).collect();
        v.step_discrete(&a).unwrap();
        for l in &mut lengths {
            *l += 1;
        }
        for s in v.finished_episodes() {
            assert!(v.terminated()[s.env_index] || v.truncated()[s.env_index]);
            assert_eq!(s.length, lengths[s.env_index]);
            assert_eq!(s.episode_return, s.length as f64); // reward 1 per step
            lengths[s.env_index] = 0;
            n += 1;
        }
        let ended = (0..4)
            .filter(|&i| v.terminated()[i] || v.truncated()[i])
            .count();
        assert_eq!(ended, v.finished_episodes().len());
    }
    assert!(n > 100);
}

/// The other environments through VecEnv: equal to E single envs stepped alike (actions,
/// observations, final observations, f32 and f64 rewards, flags, finished episodes with
/// exact float64 returns, automatic resets from the continued generator).
mod other_envs {
    use proxima_envs::{
        Acrobot, ActionScalar, EnvRef, EpisodeStats, MountainCar, MountainCarContinuous, Pendulum,
        VecEnv,
    };

    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }
        /// Uniform in [-1, 1).
        fn unit(&mut self) -> f32 {
            (self.next() >> 40) as f32 / (1u64 << 23) as f32 - 1.0
        }
    }

    /// A single env as the test drives it.
    trait Single {
        const ID: &'static str;
        fn fresh() -> Self;
        fn reset(&mut self, seed: Option<u64>) -> Vec<f32>;
        /// `(obs, reward, terminated, truncated)` for env action `a` (row of the VecEnv's
        /// action buffer).
        fn step(&mut self, a: f32) -> (Vec<f32>, f64, bool, bool);
        fn state(&self) -> Vec<f64>;
        fn elapsed(&self) -> u32;
        /// A heuristic action from the observation (reaches terminations / time limits),
        /// mixed with noise by the test.
        fn policy(obs: &[f32], noise: f32) -> f32;
        fn discrete() -> bool;
    }

    macro_rules! single {
        ($ty:ty, $discrete:expr, |$o:ident, $n:ident| $policy:expr, |$e:ident, $a:ident| $step:expr) => {
            impl Single for $ty {
                const ID: &'static str = <$ty>::ID;
                fn fresh() -> Self {
                    <$ty>::new()
                }
                fn reset(&mut self, seed: Option<u64>) -> Vec<f32> {
                    self.reset_array(seed).to_vec()
                }
                fn step(&mut self, $a: f32) -> (Vec<f32>, f64, bool, bool) {
                    let $e = self;
                    let (o, r, te, tr) = $step;
                    (o.to_vec(), r, te, tr)
                }
                fn state(&self) -> Vec<f64> {
                    <$ty>::state(self).to_vec()
                }
                fn elapsed(&self) -> u32 {
                    self.elapsed_steps()
                }
                fn policy($o: &[f32], $n: f32) -> f32 {
                    $policy
                }
                fn discrete() -> bool {
                    $discrete
                }
            }
        };
    }

    single!(
        Acrobot,
        true,
        |o, n| if n > 0.6 {
            1.0
        } else if o[4] + 0.3 * o[5] + 0.2 * n > 0.0 {
            2.0
        } else {
            0.0
        },
        |e, a| e.step_discrete(a as i64).unwrap()
    );
    single!(
        MountainCar,
        true,
        |o, n| if n > 0.7 {
            1.0
        } else if o[1] >= 0.0 {
            2.0
        } else {
            0.0
        },
        |e, a| e.step_discrete(a as i64).unwrap()
    );
    single!(
        MountainCarContinuous,
        false,
        |o, n| (if o[1] >= 0.0 { 1.0f32 } else { -1.0 } + 0.5 * n).clamp(-1.0, 1.0),
        |e, a| e.step_continuous(a).unwrap()
    );
    single!(
        Pendulum,
        false,
        |o, n| (if o[2] >= 0.0 { 2.0f32 } else { -2.0 } + n).clamp(-2.0, 2.0),
        |e, a| e.step_continuous(a).unwrap()
    );

    fn equals_singles<S: Single>(num_envs: usize, steps: usize) -> (usize, usize, usize) {
        let seed = 77;
        let mut v = VecEnv::new(S::ID, num_envs).unwrap();
        assert_eq!(v.num_envs(), num_envs);
        assert_eq!(v.spec().id, S::ID);
        assert_eq!(v.action_dim(), 1);
        let d = v.obs_dim();
        assert_eq!(d, v.spec().observation_space.dim());
        let mut singles: Vec<S> = (0..num_envs).map(|_| S::fresh()).collect();
        let obs0 = v.reset(Some(seed)).to_vec();
        assert_eq!(obs0.len(), num_envs * d);
        for (i, s) in singles.iter_mut().enumerate() {
            assert_eq!(
                &obs0[i * d..(i + 1) * d],
                &s.reset(Some(seed + i as u64))[..]
            );
        }
        let mut rng = Rng(0x5eed_1234_abcd_0001);
        let mut returns = vec![0.0f64; num_envs];
        let (mut terminations, mut truncations, mut episodes) = (0, 0, 0);
        let mut fa = vec![0f32; num_envs];
        let mut ia = vec![0i64; num_envs];
        for step in 0..steps {
            for i in 0..num_envs {
                fa[i] = S::policy(&v.observations()[i * d..(i + 1) * d], rng.unit());
                ia[i] = fa[i] as i64;
            }
            if S::discrete() {
                v.step_discrete(&ia).unwrap();
            } else {
                v.step_continuous(&fa).unwrap();
            }
            let mut expect_finished = vec![];
            for (i, s) in singles.iter_mut().enumerate() {
                let at = format!("{} step {step} env {i}", S::ID);
                let (o, r, te, tr) = s.step(fa[i]);
                returns[i] += r;
                assert_eq!(v.rewards_f64()[i].to_bits(), r.to_bits(), "{at}");
                assert_eq!(v.rewards()[i], r as f32, "{at}");
                assert_eq!((v.terminated()[i], v.truncated()[i]), (te, tr), "{at}");
                assert_eq!(&v.final_observations()[i * d..(i + 1) * d], &o[..], "{at}");
                if te || tr {
                    expect_finished.push(EpisodeStats {
                        env_index: i,
                        episode_return: returns[i],
                        length: s.elapsed(),
                    });
                    returns[i] = 0.0;
                    let first = s.reset(None);
                    assert_eq!(&v.observations()[i * d..(i + 1) * d], &first[..], "{at}");
                    terminations += te as usize;
                    truncations += tr as usize;
                } else {
                    assert_eq!(&v.observations()[i * d..(i + 1) * d], &o[..], "{at}");
                }
                assert_eq!(v.state(i), s.state(), "{at}");
                assert_eq!(v.elapsed_steps(i), s.elapsed(), "{at}");
            }
            episodes += expect_finished.len();
            assert_eq!(v.finished_episodes(), &expect_finished[..], "step {step}");
        }
        (episodes, terminations, truncations)
    }

    #[test]
    fn pendulum_equals_single_envs_and_truncates_at_200() {
        let (episodes, term, trunc) = equals_singles::<Pendulum>(6, 1000);
        assert_eq!((episodes, term, trunc), (30, 0, 30));
    }

    #[test]
    fn mountain_car_continuous_equals_single_envs() {
        let (episodes, term, _) = equals_singles::<MountainCarContinuous>(6, 1500);
        assert!(
            episodes >= 30 && term > 0,
            "{episodes} episodes, {term} terminated"
        );
    }

    #[test]
    fn acrobot_equals_single_envs() {
        let (episodes, term, _) = equals_singles::<Acrobot>(4, 3000);
        assert!(
            episodes >= 10 && term > 0,
            "{episodes} episodes, {term} terminated"
        );
    }

    #[test]
    fn mountain_car_equals_single_envs() {
        let (episodes, term, trunc) = equals_singles::<MountainCar>(4, 3000);
        assert!(
            episodes >= 20 && term > 0 && trunc > 0,
            "{episodes} episodes, {term} terminated, {trunc} truncated"
        );
    }

    #[test]
    fn continuous_rewards_keep_float64_and_returns_sum_them() {
        let mut v = VecEnv::new("Pendulum-v1", 2).unwrap();
        v.reset(Some(4));
        let mut sums = [0.0f64; 2];
        for _ in 0..200 {
            v.step_continuous(&[0.5, -1.25]).unwrap();
            for (i, sum) in sums.iter_mut().enumerate() {
                *sum += v.rewards_f64()[i];
                // Pendulum's rewards are not float32 values: the f32 buffer rounds them.
                assert_eq!(v.rewards()[i], v.rewards_f64()[i] as f32);
            }
        }
        let ended = v.finished_episodes();
        assert_eq!(ended.len(), 2);
        for s in ended {
            assert_eq!(s.length, 200);
            assert_eq!(s.episode_return.to_bits(), sums[s.env_index].to_bits());
        }
        assert_eq!(v.truncated(), &[true, true]);
    }

    #[test]
    fn set_env_state_state_and_env_ref() {
        let mut v = VecEnv::new("MountainCarContinuous-v0", 3).unwrap();
        v.reset(Some(0));
        // Just left of the flag, fast: terminates on the next step with +100.
        v.set_env_state(1, &[0.44, 0.06]);
        assert_eq!(v.state(1), vec![0.44, 0.06]);
        assert_eq!(&v.observations()[2..4], &[0.44f32, 0.06]);
        assert_eq!(&v.final_observations()[2..4], &[0.44f32, 0.06]);
        let mut expect = MountainCarContinuous::new();
        expect.reset_to([0.44, 0.06]);
        let (last, r, term, _) = expect.step_unbounded(ActionScalar::F32(0.5)).unwrap();
        v.step_continuous(&[0.0, 0.5, 0.0]).unwrap();
        assert!(term && v.terminated()[1] && r > 99.0);
        assert_eq!(v.rewards_f64()[1], r);
        assert_eq!(&v.final_observations()[2..4], &last[..]);
        assert_eq!(v.elapsed_steps(1), 0, "auto-reset");
        match v.env_ref(1) {
            EnvRef::MountainCarContinuous(e) => {
                assert_eq!(e.elapsed_steps(), 0);
                assert!(!e.state_is_f32());
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(
            v.finished_episodes(),
            &[EpisodeStats {
                env_index: 1,
                episode_return: r,
                length: 1
            }]
        );
        // Acrobot's 4-component state through the CartPole-era set_state.
        let mut a = VecEnv::new("Acrobot-v1", 1).unwrap();
        a.reset(Some(0));
        a.set_state(0, [0.5, -0.25, 0.0, 0.0]);
        assert_eq!(a.state(0), vec![0.5, -0.25, 0.0, 0.0]);
        assert!(matches!(a.env_ref(0), EnvRef::Acrobot(_)));
    }

    #[test]
    #[should_panic(expected = "VecEnv::env returns a CartPole; this VecEnv holds Pendulum-v1")]
    fn env_is_cartpole_only() {
        let v = VecEnv::new("Pendulum-v1", 1).unwrap();
        v.env(0);
    }

    #[test]
    #[should_panic(expected = "Pendulum-v1: a state has 2 components, got 4")]
    fn set_state_checks_the_length() {
        let mut v = VecEnv::new("Pendulum-v1", 1).unwrap();
        v.set_state(0, [0.0; 4]);
    }
}

/// Dropping envs keeps the others exactly as they were (state, elapsed steps, return so
/// far, buffer rows) and they step on as they would have in the full VecEnv (auto-resets
/// included: random CartPole episodes end within the 50 steps).
#[test]
fn keep_only_drops_envs_and_the_rest_step_on_unchanged() {
    for id in ["Acrobot-v1", "CartPole-v1"] {
        let mut all = VecEnv::new(id, 4).unwrap();
        let mut some = VecEnv::new(id, 4).unwrap();
        all.reset(Some(7));
        some.reset(Some(7));
        let mut rng = XorShift(99);
        for _ in 0..20 {
            let a: Vec<i64> = (0..4).map(|_| rng.bit()).collect();
            all.step_discrete(&a).unwrap();
            some.step_discrete(&a).unwrap();
        }
        some.keep_only(&[false, true, false, true]);
        assert_eq!(some.num_envs(), 2);
        assert!(some.finished_episodes().is_empty());
        let d = all.obs_dim();
        for step in 0..30 {
            for (j, i) in [1usize, 3].into_iter().enumerate() {
                let what = format!("{id}: env {i} (now {j}) at step {step}");
                assert_eq!(
                    some.observations()[j * d..(j + 1) * d],
                    all.observations()[i * d..(i + 1) * d],
                    "{what}"
                );
                assert_eq!(some.returns_so_far()[j], all.returns_so_far()[i], "{what}");
                assert_eq!(some.elapsed_steps(j), all.elapsed_steps(i), "{what}");
            }
            let a: Vec<i64> = (0..4).map(|_| rng.bit()).collect();
            all.step_discrete(&a).unwrap();
            some.step_discrete(&[a[1], a[3]]).unwrap();
            assert_eq!(some.rewards(), &[all.rewards()[1], all.rewards()[3]]);
        }
        // A length that is not the envs' is refused with a panic, not misread.
        let short =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| some.keep_only(&[true])));
        assert!(short.is_err(), "{id}");
    }
}

/// The same for a continuous environment (Pendulum-v1, float64 rewards).
#[test]
fn keep_only_keeps_continuous_envs_unchanged() {
    let mut all = VecEnv::new("Pendulum-v1", 3).unwrap();
    let mut some = VecEnv::new("Pendulum-v1", 3).unwrap();
    all.reset(Some(11));
    some.reset(Some(11));
    let torque = |k: usize, i: usize| ((k * 7 + i * 3) % 9) as f32 * 0.5 - 2.0;
    for k in 0..10 {
        let a: Vec<f32> = (0..3).map(|i| torque(k, i)).collect();
        all.step_continuous(&a).unwrap();
        some.step_continuous(&a).unwrap();
    }
    some.keep_only(&[true, false, true]);
    for k in 10..40 {
        let a: Vec<f32> = (0..3).map(|i| torque(k, i)).collect();
        all.step_continuous(&a).unwrap();
        some.step_continuous(&[a[0], a[2]]).unwrap();
        assert_eq!(
            some.observations()[..3],
            all.observations()[..3],
            "step {k}"
        );
        assert_eq!(
            some.observations()[3..],
            all.observations()[6..],
            "step {k}"
        );
        assert_eq!(
            some.rewards_f64()[..],
            [all.rewards_f64()[0], all.rewards_f64()[2]]
        );
        assert_eq!(
            some.returns_so_far(),
            [all.returns_so_far()[0], all.returns_so_far()[2]]
        );
    }
}
