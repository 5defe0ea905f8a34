//! Times the solved-rule judgement of a checkpoint (100 episodes, then the 300 of the
//! confirmation) with the confirmation on one thread and on two, as the background
//! evaluator plays it.
//!
//! `cargo run --release -p proxima-learner --example eval_threads -- runs/NAME/checkpoint [REPEATS]`
use proxima_learner::evaluate::evaluate_solved_split;
use std::time::Instant;

fn main() {
    let mut args = std::env::args().skip(1);
    let dir = std::path::PathBuf::from(
        args.next()
            .expect("usage: eval_threads CHECKPOINT_DIR [REPEATS]"),
    );
    let repeats: usize = args
        .next()
        .map_or(5, |r| r.parse().expect("REPEATS: a number"));
    let (file, flat) = proxima_policy::checkpoint::read_policy(&dir).expect("a policy checkpoint");
    let mut policy = proxima_policy::HostPolicy::new(&file.arch).expect("its architecture");
    policy.load_flat(&flat).expect("its weights");
    let threshold = proxima_envs::make(&file.env_id)
        .expect("a known environment")
        .spec()
        .reward_threshold;
    let mut ms = [Vec::new(), Vec::new()];
    for _ in 0..repeats {
        for (i, threads) in [1, 2].into_iter().enumerate() {
            let mut policies = vec![policy.clone(); threads];
            let t = Instant::now();
            let r = evaluate_solved_split(
                &mut policies,
                &file.env_id,
                100,
                5,
                Some(threshold),
                threshold,
                300,
            )
            .expect("evaluation");
            ms[i].push(t.elapsed().as_secs_f64() * 1e3);
            if ms[i].len() == 1 {
                println!(
                    "{threads} thread(s): mean {:.2}, confirmation {:?}",
                    r.mean, r.confirm_mean
                );
            }
        }
    }
    for (i, threads) in [1, 2].into_iter().enumerate() {
        ms[i].sort_by(f64::total_cmp);
        println!(
            "{threads} thread(s): median {:.1} ms over {repeats}",
            ms[i][repeats / 2]
        );
    }
}
