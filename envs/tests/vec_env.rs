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
