//! Trains in-process over several seeds and prints the median steps and seconds to solved:
//! `cargo run --release -p proxima-learner --example quick_train -- fast 10 'learning_rate = 3e-3'`
//! (preset, number of seeds, optional TOML overrides). Used to choose the `fast` preset.
use proxima_learner::{in_process::train_in_process, PpoConfig, Preset};

fn main() {
    tch::set_num_threads(1);
    let args: Vec<String> = std::env::args().collect();
    let preset: Preset = args
        .get(1)
        .map(|s| s.parse().expect("preset"))
        .unwrap_or(Preset::Fast);
    let seeds: u64 = args
        .get(2)
        .map(|s| s.parse().expect("seed count"))
        .unwrap_or(10);
    let overrides = args
        .get(3)
        .map(|s| s.replace(';', "\n"))
        .unwrap_or_default();
    let mut steps = Vec::new();
    let mut secs = Vec::new();
    let mut solved = 0;
    for seed in 1..=seeds {
        let mut cfg = PpoConfig::preset(preset);
        cfg.apply(&PpoConfig::overrides_from_toml(&overrides).expect("overrides"));
        cfg.seed = seed;
        let s = train_in_process(&cfg, None, &|| false, true, false).expect("training");
        solved += s.solved as u32;
        steps.push(if s.solved { s.env_steps } else { u64::MAX });
        secs.push(s.wall_seconds);
        println!(
            "seed {seed:2}: solved {} steps {:6} updates {:3} {:.2}s",
            s.solved, s.env_steps, s.updates, s.wall_seconds
        );
    }
    steps.sort();
    secs.sort_by(|a, b| a.total_cmp(b));
    let med = |v: &[u64]| (v[(v.len() - 1) / 2] as f64 + v[v.len() / 2] as f64) / 2.0;
    let n = secs.len();
    println!(
        "solved {solved}/{seeds}  median steps {:.0}  median seconds {:.2}  [{}]",
        med(&steps),
        (secs[(n - 1) / 2] + secs[n / 2]) / 2.0,
        args.get(3).map(String::as_str).unwrap_or("")
    );
}
