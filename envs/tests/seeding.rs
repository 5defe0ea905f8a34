//! Seeding: reset(Some(seed)) reseeds, None continues; CartPole's reset values in [-0.05, 0.05),
//! the other environments' reset distributions in `other_envs`.

use proxima_envs::{Action, CartPole, Env};

fn trajectory(env: &mut CartPole, seed: u64, steps: usize) -> Vec<[f64; 4]> {
    let mut out = vec![];
    env.reset(Some(seed));
    out.push(env.state());
    let mut x: u64 = 0x9E3779B97F4A7C15;
    for _ in 0..steps {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let r = env.step(Action::Discrete((x & 1) as i64)).unwrap();
        if r.terminated || r.truncated {
            env.reset(None);
        }
        out.push(env.state());
    }
    out
}

#[test]
fn same_seed_same_trajectory() {
    let (mut a, mut b) = (CartPole::new(), CartPole::new());
    let ta = trajectory(&mut a, 123, 2000);
    let tb = trajectory(&mut b, 123, 2000);
    assert_eq!(ta, tb);
    // Includes automatic resets with the continued generator: more than one episode.
    assert!(
        ta.iter()
            .filter(|s| s.iter().all(|v| v.abs() < 0.05))
            .count()
            > 5
    );
    // The same env reseeded repeats itself too.
    assert_eq!(trajectory(&mut a, 123, 2000), ta);
}

#[test]
fn same_seed_same_reset_obs() {
    let (mut a, mut b) = (CartPole::new(), CartPole::new());
    let oa = a.reset(Some(7)).to_vec();
    assert_eq!(b.reset(Some(7)), &oa[..]);
    assert_eq!(oa, a.state().map(|v| v as f32).to_vec());
    // None continues the generator: a different state, but the same in both envs.
    let na = a.reset(None).to_vec();
    assert_ne!(na, oa);
    assert_eq!(b.reset(None), &na[..]);
}

#[test]
fn different_seeds_differ() {
    let mut env = CartPole::new();
    let mut seen = std::collections::HashSet::new();
    for seed in 0..100u64 {
        env.reset(Some(seed));
        assert!(
            seen.insert(env.state().map(f64::to_bits)),
            "seed {seed} repeats a reset state"
        );
    }
    let (mut a, mut b) = (CartPole::new(), CartPole::new());
    assert_ne!(trajectory(&mut a, 1, 50), trajectory(&mut b, 2, 50));
}

#[test]
fn reset_values_in_range() {
    let mut env = CartPole::new();
    env.reset(Some(99));
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for _ in 0..20_000 {
        env.reset(None);
        for v in env.state() {
            assert!((-0.05..0.05).contains(&v), "{v} outside [-0.05, 0.05)");
            lo = lo.min(v);
            hi = hi.max(v);
        }
        assert_eq!(env.elapsed_steps(), 0);
    }
    // The whole interval is used (80k uniform draws).
    assert!(lo < -0.0499 && hi > 0.0499, "range [{lo}, {hi}]");
}

#[test]
fn unseeded_envs_differ() {
    let (mut a, mut b) = (CartPole::new(), CartPole::new());
    assert_ne!(a.reset(None).to_vec(), b.reset(None).to_vec());
}

/// The reset distribution of each other environment: Gymnasium's ranges, drawn from the
/// env's own seeded generator (20,000 resets each), the whole range used; reseeding repeats.
mod other_envs {
    use proxima_envs::{Acrobot, Env, MountainCar, MountainCarContinuous, Pendulum};
    use std::f64::consts::PI;

    /// Draws `n` reset states through `reset(None)` after `reset(Some(seed))`, checks that
    /// the same seed repeats them in a fresh env, and returns them per component.
    fn draws<E: Env, const N: usize>(
        new: impl Fn() -> E,
        state: impl Fn(&E) -> [f64; N],
        seed: u64,
        n: usize,
    ) -> Vec<[f64; N]> {
        let (mut a, mut b) = (new(), new());
        a.reset(Some(seed));
        b.reset(Some(seed));
        let mut out = vec![state(&a)];
        assert_eq!(state(&a), state(&b));
        for _ in 1..n {
            let oa = a.reset(None).to_vec();
            assert_eq!(b.reset(None), &oa[..]);
            out.push(state(&a));
            assert_eq!(state(&a), state(&b));
        }
        // Different seeds, different first states.
        let mut c = new();
        c.reset(Some(seed + 1));
        assert_ne!(state(&c), out[0]);
        out
    }

    fn range(v: &[f64]) -> (f64, f64) {
        v.iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
                (lo.min(x), hi.max(x))
            })
    }

    #[test]
    fn acrobot_uniform_pm_0_1_as_float32() {
        let d = draws(Acrobot::new, Acrobot::state, 11, 20_000);
        for k in 0..4 {
            let col: Vec<f64> = d.iter().map(|s| s[k]).collect();
            for &v in &col {
                // Gymnasium rounds the draw to float32: 0.1 may round up to 0.1f32.
                assert!((-0.1..=0.1f32 as f64).contains(&v), "{v}");
                assert_eq!(v as f32 as f64, v, "{v} is not a float32");
            }
            let (lo, hi) = range(&col);
            assert!(lo < -0.0999 && hi > 0.0999, "component {k}: [{lo}, {hi}]");
        }
        let mut env = Acrobot::new();
        let obs = env.reset(Some(5)).to_vec();
        let s = env.state();
        assert_eq!(obs.len(), 6);
        assert_eq!(&obs[4..], &[s[2] as f32, s[3] as f32]);
        assert!(
            (obs[0] as f64 - s[0].cos()).abs() < 1e-7 && (obs[1] as f64 - s[0].sin()).abs() < 1e-7
        );
        assert_eq!(env.elapsed_steps(), 0);
    }

    #[test]
    fn mountain_cars_position_uniform_velocity_zero() {
        let a = draws(MountainCar::new, MountainCar::state, 12, 20_000);
        let b = draws(
            MountainCarContinuous::new,
            MountainCarContinuous::state,
            12,
            20_000,
        );
        for d in [&a, &b] {
            let pos: Vec<f64> = d.iter().map(|s| s[0]).collect();
            assert!(pos.iter().all(|p| (-0.6..-0.4).contains(p)));
            assert!(d.iter().all(|s| s[1] == 0.0));
            let (lo, hi) = range(&pos);
            assert!(lo < -0.5999 && hi > -0.4001, "[{lo}, {hi}]");
        }
        // Same generator, same draws: the two cars start alike for the same seed.
        assert_eq!(a, b);
        let mut env = MountainCarContinuous::new();
        env.reset(Some(1));
        assert!(!env.state_is_f32(), "Gymnasium's reset state is float64");
    }

    #[test]
    fn pendulum_angle_and_speed_uniform() {
        let d = draws(Pendulum::new, Pendulum::state, 13, 20_000);
        let th: Vec<f64> = d.iter().map(|s| s[0]).collect();
        let thdot: Vec<f64> = d.iter().map(|s| s[1]).collect();
        assert!(th.iter().all(|v| (-PI..PI).contains(v)));
        assert!(thdot.iter().all(|v| (-1.0..1.0).contains(v)));
        let (lo, hi) = range(&th);
        assert!(lo < -PI + 0.001 && hi > PI - 0.001, "[{lo}, {hi}]");
        let (lo, hi) = range(&thdot);
        assert!(lo < -0.999 && hi > 0.999, "[{lo}, {hi}]");
        // Roughly uniform: the mean of 20,000 draws is near 0.
        let mean = th.iter().sum::<f64>() / th.len() as f64;
        assert!(mean.abs() < 0.06, "{mean}");
    }
}
