use proxima_learner::{local::train_in_process, PpoConfig, Preset};
fn main() {
    tch::set_num_threads(1);
    let args: Vec<String> = std::env::args().collect();
    let preset: Preset = args
        .get(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(Preset::Fast);
    let seed: u64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(1);
    let mut cfg = PpoConfig::preset(preset);
    cfg.seed = seed;
    let t = std::time::Instant::now();
    let s = train_in_process(&cfg, None, &|| false, false).unwrap();
    println!("{:?} {:.2}s", s, t.elapsed().as_secs_f64());
}
