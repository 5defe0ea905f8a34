//! Raw stepping throughput of every environment: one env through its inherent checked step
//! (`step_discrete` / `step_continuous`), and `VecEnv::step_discrete` /
//! `VecEnv::step_continuous` with E = 1, 16, 64, 256. Actions come from a xorshift generator
//! (uniform over the action space); each measurement is repeated 7 times (~0.3 s in all) and
//! the median is printed. CartPole-v1's rows come first, under the names they always had.
//!
//! Run: `taskset -c 1 cargo bench -p proxima-envs` (one core).

use std::hint::black_box;
use std::time::{Duration, Instant};

use proxima_envs::{
    Acrobot, CartPole, Env, MountainCar, MountainCarContinuous, Pendulum, Space, VecEnv, KNOWN_ENVS,
};

const REPEATS: usize = 7;
const TOTAL: Duration = Duration::from_millis(300);

#[inline(always)]
fn xorshift(x: &mut u64) -> u64 {
    *x ^= *x << 13;
    *x ^= *x >> 7;
    *x ^= *x << 17;
    *x
}

/// Runs `f(iters)` (which performs `iters * steps_per_iter` env steps), calibrated so that
/// the repeats take about `TOTAL`; returns (median, min, max) in Msteps/s.
fn measure(steps_per_iter: usize, mut f: impl FnMut(u64)) -> (f64, f64, f64) {
    // Calibrate.
    let mut iters = 1u64;
    loop {
        let t = Instant::now();
        f(iters);
        let dt = t.elapsed();
        if dt > Duration::from_millis(5) {
            let per_rep = TOTAL.as_secs_f64() / REPEATS as f64;
            iters = ((iters as f64) * per_rep / dt.as_secs_f64()).max(1.0) as u64;
            break;
        }
        iters *= 2;
    }
    let mut rates: Vec<f64> = (0..REPEATS)
        .map(|_| {
            let t = Instant::now();
            f(iters);
            (iters as f64 * steps_per_iter as f64) / t.elapsed().as_secs_f64() / 1e6
        })
        .collect();
    rates.sort_by(|a, b| a.partial_cmp(b).unwrap());
    (rates[REPEATS / 2], rates[0], rates[REPEATS - 1])
}

/// A uniform float in [-1, 1) from the top bits of a xorshift draw.
#[inline(always)]
fn unit(x: &mut u64) -> f32 {
    (xorshift(x) >> 40) as f32 / (1u64 << 23) as f32 - 1.0
}

fn main() {
    println!("Raw steps, median of {REPEATS} (min..max), Msteps/s");
    println!("{:<40} {:>10} {:>20}", "case", "median", "range");
    let row = |name: &str, (med, lo, hi): (f64, f64, f64)| {
        println!("{name:<40} {med:>10.2} {:>20}", format!("{lo:.2}..{hi:.2}"));
    };
    let mut x = 0x2545F4914F6CDD1Du64;

    let mut env = CartPole::new();
    env.reset(Some(0));
    let r = measure(1, |iters| {
        for _ in 0..iters {
            let a = (xorshift(&mut x) >> 63) as i64;
            let (obs, _r, term, trunc) = env.step_discrete(black_box(a)).unwrap();
            black_box(obs);
            if term | trunc {
                env.reset(None);
            }
        }
    });
    row("CartPole::step_discrete", r);
    vec_rows("CartPole-v1", "VecEnv", &mut x, &row);

    // The other environments' single-env steps (checked, as a user calls them).
    macro_rules! single_discrete {
        ($ty:ty, $n:expr) => {{
            let mut env = <$ty>::new();
            env.reset(Some(0));
            let r = measure(1, |iters| {
                for _ in 0..iters {
                    let a = (((xorshift(&mut x) >> 32) * $n) >> 32) as i64;
                    let (obs, _r, term, trunc) = env.step_discrete(black_box(a)).unwrap();
                    black_box(obs);
                    if term | trunc {
                        env.reset(None);
                    }
                }
            });
            row(&format!("{}::step_discrete", <$ty>::ID), r);
        }};
    }
    macro_rules! single_continuous {
        ($ty:ty, $high:expr) => {{
            let mut env = <$ty>::new();
            env.reset(Some(0));
            let r = measure(1, |iters| {
                for _ in 0..iters {
                    let a = unit(&mut x) * $high;
                    let (obs, _r, term, trunc) = env.step_continuous(black_box(a)).unwrap();
                    black_box(obs);
                    if term | trunc {
                        env.reset(None);
                    }
                }
            });
            row(&format!("{}::step_continuous", <$ty>::ID), r);
        }};
    }
    single_discrete!(Acrobot, 3);
    single_discrete!(MountainCar, 3);
    single_continuous!(MountainCarContinuous, 1.0);
    single_continuous!(Pendulum, 2.0);
    for id in &KNOWN_ENVS[1..] {
        vec_rows(id, &format!("{id} VecEnv"), &mut x, &row);
    }
}

/// (median, min, max) in Msteps/s.
type Rates = (f64, f64, f64);

/// `VecEnv` rows of `id` with E = 1, 16, 64, 256 (discrete or continuous actions, uniform
/// over the action space).
fn vec_rows(id: &str, label: &str, x: &mut u64, row: &dyn Fn(&str, Rates)) {
    for e in [1usize, 16, 64, 256] {
        let mut v = VecEnv::new(id, e).unwrap();
        v.reset(Some(0));
        let r = match v.spec().action_space.clone() {
            Space::Discrete { n } => {
                let mut actions = vec![0i64; e];
                measure(e, |iters| {
                    for _ in 0..iters {
                        for a in actions.iter_mut() {
                            // CartPole's draw as it always was; else multiply-shift.
                            *a = if n == 2 {
                                (xorshift(x) >> 63) as i64
                            } else {
                                (((xorshift(x) >> 32) * n as u64) >> 32) as i64
                            };
                        }
                        v.step_discrete(black_box(&actions)).unwrap();
                        black_box(v.observations());
                    }
                })
            }
            Space::Box { high, .. } => {
                let mut actions = vec![0f32; e * high.len()];
                measure(e, |iters| {
                    for _ in 0..iters {
                        for (k, a) in actions.iter_mut().enumerate() {
                            *a = unit(x) * high[k % high.len()];
                        }
                        v.step_continuous(black_box(&actions)).unwrap();
                        black_box(v.observations());
                    }
                })
            }
        };
        row(&format!("{label} E={e}"), r);
    }
}
