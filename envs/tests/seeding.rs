//! Seeding: reset(Some(seed)) reseeds, None continues; reset values in [-0.05, 0.05).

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
