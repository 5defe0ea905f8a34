//! The command line: section selection, sizes, output file, and the hidden subcommands the
//! benchmark starts itself with.

use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

/// One part of the benchmark.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Section {
    /// Time to solved of the real `launch` command over several seeds.
    Time,
    /// Environment steps/s of one actor's collection loop, in-process and 2 processes.
    Actor,
    /// Samples/s through the PPO update, proxima beside a plain tch reference.
    Learner,
    /// The FLOP floor of a gradient step (its matmuls alone, bare) against the learner's
    /// samples/s, minibatches 64-4096, and a profile of one step.
    Floor,
    /// Sustained env steps/s of `launch --actors 2` on a step budget with an unreachable
    /// threshold, and where the learner's and the actors' time goes; only with --only sustained.
    Sustained,
    /// Rollout and weights latency and bandwidth over iceoryx2.
    Transport,
    /// The same through the bridge (iceoryx2's Zenoh tunnel) between two domains standing for
    /// two hosts, the bridge's pacing, and time to solved with 2 remote against 2 local actors.
    Tunnel,
    /// The Python references (tutorial in PyTorch, Stable-Baselines3, CleanRL-style) run on
    /// the spot; only with --peers or --only peers (a first run installs them into .venv/).
    Peers,
    /// The classic-control suite: proxima's `launch --actors 2` on each task over
    /// --suite-seeds, and Stable-Baselines3 with rl-zoo's settings beside it with --peers or
    /// --suite-peers; only with --only suite, --peers or --suite-peers.
    Suite,
}

impl Section {
    /// Every section, in the order they run and print.
    pub const ALL: [Section; 9] = [
        Section::Time,
        Section::Actor,
        Section::Learner,
        Section::Floor,
        Section::Sustained,
        Section::Transport,
        Section::Tunnel,
        Section::Peers,
        Section::Suite,
    ];
}

fn parse_seeds(text: &str) -> Result<Seeds, String> {
    crate::suite::parse_seeds(text).map(Seeds)
}

/// A list of seeds given as `1-5`, `1,3,7` or `101-105,200`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Seeds(pub Vec<u64>);

/// proxima's benchmarks: time to solved, actor and learner throughput, transport latency.
/// Prints one table and writes it as JSON.
#[derive(Debug, Parser)]
#[command(name = "proxima-bench", version)]
pub struct Cli {
    /// Sections to run, comma-separated (default: time, actor, learner, transport, tunnel; peers
    /// and suite are added by --peers, suite by --suite-peers)
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<Section>,
    /// Seeds of the time-to-solved runs (1..=N, each with --actors 2 and --actors 1)
    #[arg(long, default_value_t = 10)]
    pub seeds: u32,
    /// Where to write the JSON results
    #[arg(long, default_value = "bench-results.json")]
    pub out: PathBuf,
    /// Repeats of each throughput measurement (the table shows their median, min, max)
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Seconds of one throughput repeat (at least)
    #[arg(long, default_value_t = 0.5)]
    pub seconds: f64,
    /// libtorch threads of every benchmark process (proxima's processes use 1)
    #[arg(long, default_value_t = 1, global = true)]
    pub torch_threads: i32,
    /// The launch binary of the time-to-solved runs (default: next to this binary)
    #[arg(long)]
    pub launch: Option<PathBuf>,
    /// Tiny sizes, to check that everything runs (numbers not meaningful)
    #[arg(long)]
    pub quick: bool,
    /// Also run the Python references (the tutorial's algorithm in PyTorch, Stable-Baselines3
    /// PPO with rl-zoo settings, CleanRL's ppo.py defaults) over the same seeds, and the
    /// ratios to proxima's time to solved; the first run installs them into .venv/
    #[arg(long)]
    pub peers: bool,
    /// Which Python references --peers runs, comma-separated
    #[arg(long, value_delimiter = ',', default_value = "tutorial,sb3,cleanrl")]
    pub peer_systems: Vec<String>,
    /// Environments of the sustained section, comma-separated
    #[arg(long, value_delimiter = ',', default_value = "CartPole-v1,Acrobot-v1")]
    pub sustained_envs: Vec<String>,
    /// The step budget of each sustained run
    #[arg(long, default_value_t = 2_000_000)]
    pub sustained_steps: u64,
    /// Runs per environment of the sustained section (seeds 1..=N)
    #[arg(long, default_value_t = 1)]
    pub sustained_runs: u32,
    /// The learner's --update-threads of the sustained section's runs, comma-separated (each
    /// seed runs with each in turn; with 1 among them, each other's ratio to it)
    #[arg(long, value_delimiter = ',', default_value = "1,auto",
          value_parser = clap::builder::PossibleValuesParser::new(["1", "2", "auto"]))]
    pub sustained_update_threads: Vec<String>,
    /// Another build's launch binary (e.g. an older commit's, as `scripts/build-baseline`
    /// makes it), run by the sustained section on each seed in the same turn: the ratio of
    /// this build to it
    #[arg(long, value_name = "LAUNCH")]
    pub sustained_baseline: Option<PathBuf>,
    /// Tasks of the suite section, comma-separated
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "CartPole-v1,Acrobot-v1,MountainCar-v0,MountainCarContinuous-v0,Pendulum-v1",
        value_parser = clap::builder::PossibleValuesParser::new(crate::suite::TASKS.map(|t| t.0)),
    )]
    pub suite_envs: Vec<String>,
    /// proxima's seeds in the suite section (`1-5`, `1,3,7`, `101-110`)
    #[arg(long, default_value = "1-5", value_parser = parse_seeds)]
    pub suite_seeds: Seeds,
    /// Run Stable-Baselines3 (rl-zoo's settings) beside proxima in the suite section (also on
    /// with --peers); adds the suite section when --only does not name it
    #[arg(long)]
    pub suite_peers: bool,
    /// Stable-Baselines3's seeds in the suite section
    #[arg(long, default_value = "1-3", value_parser = parse_seeds)]
    pub suite_peer_seeds: Seeds,
    /// Tasks Stable-Baselines3 runs on in the suite section (default: every suite task)
    #[arg(
        long,
        value_delimiter = ',',
        value_parser = clap::builder::PossibleValuesParser::new(crate::suite::TASKS.map(|t| t.0)),
    )]
    pub suite_peer_envs: Option<Vec<String>>,
    #[command(subcommand)]
    pub worker: Option<Worker>,
}

impl Cli {
    /// The sections to run, in [`Section::ALL`]'s order: those of --only (default: every
    /// section but peers and suite); --peers adds peers and suite (the suite with SB3),
    /// --suite-peers adds suite.
    pub fn sections(&self) -> Vec<Section> {
        let added = |s: Section| match s {
            Section::Peers => self.peers,
            Section::Suite => self.peers || self.suite_peers,
            _ => false,
        };
        Section::ALL
            .into_iter()
            .filter(|s| {
                added(*s)
                    || if self.only.is_empty() {
                        !matches!(s, Section::Peers | Section::Suite | Section::Sustained)
                    } else {
                        self.only.contains(s)
                    }
            })
            .collect()
    }
}

/// Processes the benchmark starts itself with (hidden from --help).
#[derive(Debug, Subcommand)]
pub enum Worker {
    /// One process of the multi-process actor throughput case.
    #[command(hide = true)]
    ActorWorker {
        #[arg(long)]
        acting: crate::actor::Acting,
        #[arg(long)]
        envs: usize,
        #[arg(long)]
        steps: usize,
        #[arg(long)]
        repeats: usize,
        #[arg(long)]
        seconds: f64,
        #[arg(long)]
        seed: u64,
        /// CLOCK_MONOTONIC ns at which to start measuring.
        #[arg(long)]
        start_at_ns: u64,
    },
    /// The rollout publisher of a transport measurement.
    #[command(hide = true)]
    RolloutPub {
        #[arg(long)]
        run: String,
        #[arg(long)]
        steps: u32,
        #[arg(long)]
        envs: u32,
        #[arg(long)]
        count: usize,
        #[arg(long)]
        interval_us: u64,
        #[arg(long)]
        send_timeout_ms: u64,
    },
    /// One weights subscriber of a broadcast measurement.
    #[command(hide = true)]
    WeightsSub {
        #[arg(long)]
        run: String,
        #[arg(long)]
        index: usize,
        #[arg(long)]
        params: usize,
    },
}

#[cfg(test)]
mod tests {
    use super::*;
    use Section::*;

    fn sections(args: &[&str]) -> Vec<Section> {
        Cli::try_parse_from(std::iter::once("proxima-bench").chain(args.iter().copied()))
            .unwrap()
            .sections()
    }

    /// The default run leaves peers and suite out; --peers adds both, --suite-peers the
    /// suite; --only picks.
    #[test]
    fn section_selection() {
        let default: Vec<Section> = Section::ALL
            .into_iter()
            .filter(|s| !matches!(s, Peers | Suite | Sustained))
            .collect();
        assert!(default.contains(&Time) && default.contains(&Transport));
        assert_eq!(sections(&[]), default);
        let all_but_sustained: Vec<Section> = Section::ALL
            .into_iter()
            .filter(|s| *s != Sustained)
            .collect();
        assert_eq!(sections(&["--peers"]), all_but_sustained);
        assert_eq!(sections(&["--only", "sustained"]), vec![Sustained]);
        let mut with_suite = default.clone();
        with_suite.push(Suite);
        assert_eq!(sections(&["--suite-peers"]), with_suite);
        assert_eq!(sections(&["--only", "suite"]), vec![Suite]);
        assert_eq!(sections(&["--only", "suite", "--suite-peers"]), vec![Suite]);
        assert_eq!(sections(&["--only", "peers"]), vec![Peers]);
        assert_eq!(
            sections(&["--only", "time", "--peers"]),
            vec![Time, Peers, Suite]
        );
    }

    #[test]
    fn suite_flags() {
        let cli = Cli::try_parse_from(["proxima-bench"]).unwrap();
        assert_eq!(cli.suite_seeds, Seeds(vec![1, 2, 3, 4, 5]));
        assert_eq!(cli.suite_peer_seeds, Seeds(vec![1, 2, 3]));
        assert_eq!(cli.suite_envs.len(), 5);
        assert!(cli.suite_peer_envs.is_none());
        let cli = Cli::try_parse_from([
            "proxima-bench",
            "--suite-seeds",
            "101-110",
            "--suite-envs",
            "Acrobot-v1,Pendulum-v1",
            "--suite-peer-envs",
            "Pendulum-v1",
        ])
        .unwrap();
        assert_eq!(cli.suite_seeds.0, (101..=110).collect::<Vec<u64>>());
        assert_eq!(cli.suite_envs, vec!["Acrobot-v1", "Pendulum-v1"]);
        assert_eq!(cli.suite_peer_envs, Some(vec!["Pendulum-v1".to_string()]));
        assert!(Cli::try_parse_from(["proxima-bench", "--suite-envs", "Pong-v5"]).is_err());
        assert!(Cli::try_parse_from(["proxima-bench", "--suite-seeds", "3-1"]).is_err());
    }
}
