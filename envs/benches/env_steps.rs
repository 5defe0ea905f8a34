//! Raw stepping throughput of CartPole-v1: one env through `CartPole::step_discrete`, and
//! `VecEnv::step_discrete` with E = 1, 16, 64, 256. Actions come from a xorshift generator;
//! each measurement is repeated 7 times (~0.3 s in all) and the median is printed.
//!
//! Run: `taskset -c 1 cargo bench -p proxima-envs` (one core).

use std::hint::black_box;
use std::time::{Duration, Instant};

use proxima_envs::{CartPole, Env, VecEnv};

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

fn main() {
    println!("CartPole-v1 raw steps, median of {REPEATS} (min..max), Msteps/s");
    println!("{:<28} {:>10} {:>20}", "case", "median", "range");
    let row = |name: &str, (med, lo, hi): (f64, f64, f64)| {
        println!("{name:<28} {med:>10.2} {:>20}", format!("{lo:.2}..{hi:.2}"));
    };

    let mut env = CartPole::new();
    env.reset(Some(0));
    let mut x = 0x2545F4914F6CDD1Du64;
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

    for e in [1usize, 16, 64, 256] {
        let mut v = VecEnv::new("CartPole-v1", e).unwrap();
        v.reset(Some(0));
        let mut actions = vec![0i64; e];
        let r = measure(e, |iters| {
            for _ in 0..iters {
                for a in actions.iter_mut() {
                    *a = (xorshift(&mut x) >> 63) as i64;
                }
                v.step_discrete(black_box(&actions)).unwrap();
                black_box(v.observations());
            }
        });
        row(&format!("VecEnv E={e}"), r);
    }
}
