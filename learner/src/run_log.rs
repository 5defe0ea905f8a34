//! The bookkeeping of a training run: counters, the per-update metrics (CSV in the run
//! directory, written row by row so a crash loses nothing already measured), the
//! tutorial-style progress lines and the decision to stop.

use crate::config::{PpoConfig, SolvedCriterion};
use crate::evaluate::{rolling_mean, EvalResult};
use crate::update::UpdateMetrics;
use proxima_protocol::RejectionCounts;
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::Instant;

/// Why a run stopped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    Solved,
    MaxUpdates,
    MaxEnvSteps,
    MaxSeconds,
    /// Ctrl-C, SIGTERM or a stop request.
    Interrupted,
    Failed(String),
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Solved => write!(f, "solved"),
            Self::MaxUpdates => write!(f, "the update budget (max_updates) was spent"),
            Self::MaxEnvSteps => write!(f, "the step budget (max_env_steps) was spent"),
            Self::MaxSeconds => write!(f, "the time budget (max_seconds) was spent"),
            Self::Interrupted => write!(f, "interrupted"),
            Self::Failed(e) => write!(f, "failed: {e}"),
        }
    }
}

/// One row of `metrics.csv`: one update.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MetricsRow {
    pub update: u64,
    pub env_steps: u64,
    pub episodes: u64,
    /// Seconds since the learner started (continues across a resume).
    pub wall_seconds: f64,
    /// Mean return of the last n_trials training episodes.
    pub train_return_mean: f64,
    /// Mean return of the greedy evaluation of this update's policy: over all its episodes,
    /// or, for an evaluation that stopped early because the threshold was out of reach,
    /// over the episodes it finished (see `test_complete`). NaN when this update's policy
    /// was not evaluated.
    pub test_return: f64,
    /// Episodes behind `test_return` (0 when this update was not evaluated).
    pub test_episodes: u64,
    /// 1 when `test_return` is over every evaluation episode, 0 for a partial evaluation
    /// (and for an update that was not evaluated).
    pub test_complete: u8,
    /// Mean of the last n_trials evaluation means, partial ones included (the tutorial's
    /// "mean test rewards"); NaN before the first evaluation.
    pub test_return_rolling: f64,
    #[serde(flatten)]
    pub update_metrics: UpdateMetrics,
    /// Environment steps per second over the last update interval.
    pub steps_per_second: f64,
    /// Mean policy lag of the batch, in versions.
    pub policy_lag: f64,
    /// Rollouts rejected as invalid so far.
    pub rejected_rollouts: u64,
    /// Rollouts dropped as older than max_policy_lag so far.
    pub stale_rollouts: u64,
}

const CSV_COLUMNS: &[&str] = &[
    "update",
    "env_steps",
    "episodes",
    "wall_seconds",
    "train_return_mean",
    "test_return",
    "test_episodes",
    "test_complete",
    "test_return_rolling",
    "policy_loss",
    "value_loss",
    "entropy",
    "approx_kl",
    "clip_fraction",
    "explained_variance",
    "grad_norm",
    "learning_rate",
    "epochs",
    "steps_per_second",
    "policy_lag",
    "rejected_rollouts",
    "stale_rollouts",
];

/// The TensorBoard scalars of one row, tagged as Stable-Baselines3 tags its logs (its
/// `rollout/`, `eval/`, `train/` and `time/` groups; `train/entropy_loss` is minus the
/// entropy, as there), plus proxima's own counters under the same groups. The x axis is
/// environment steps. Evaluation scalars only where the row's update was evaluated.
pub fn tensorboard_scalars(row: &MetricsRow) -> Vec<(&'static str, f32)> {
    let m = &row.update_metrics;
    let mut v = vec![
        ("rollout/ep_rew_mean", row.train_return_mean as f32),
        ("rollout/policy_lag", row.policy_lag as f32),
        ("rollout/rejected_rollouts", row.rejected_rollouts as f32),
        ("rollout/stale_rollouts", row.stale_rollouts as f32),
        ("train/policy_gradient_loss", m.policy_loss as f32),
        ("train/value_loss", m.value_loss as f32),
        ("train/entropy_loss", -m.entropy as f32),
        ("train/approx_kl", m.approx_kl as f32),
        ("train/clip_fraction", m.clip_fraction as f32),
        ("train/explained_variance", m.explained_variance as f32),
        ("train/grad_norm", m.grad_norm as f32),
        ("train/learning_rate", m.learning_rate as f32),
        ("train/n_epochs", m.epochs as f32),
        ("time/fps", row.steps_per_second as f32),
        ("time/time_elapsed", row.wall_seconds as f32),
        ("time/iterations", row.update as f32),
    ];
    if row.test_episodes > 0 {
        v.push(("eval/mean_reward", row.test_return as f32));
        v.push(("eval/n_episodes", row.test_episodes as f32));
        v.push(("eval/complete", row.test_complete as f32));
    }
    if row.test_return_rolling.is_finite() {
        v.push(("eval/mean_reward_rolling", row.test_return_rolling as f32));
    }
    v.retain(|(_, x)| x.is_finite());
    v
}

impl MetricsRow {
    fn csv_line(&self) -> String {
        let m = &self.update_metrics;
        format!(
            "{},{},{},{:.4},{:.3},{:.3},{},{},{:.3},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.3e},{},{:.1},{:.3},{},{}",
            self.update,
            self.env_steps,
            self.episodes,
            self.wall_seconds,
            self.train_return_mean,
            self.test_return,
            self.test_episodes,
            self.test_complete,
            self.test_return_rolling,
            m.policy_loss,
            m.value_loss,
            m.entropy,
            m.approx_kl,
            m.clip_fraction,
            m.explained_variance,
            m.grad_norm,
            m.learning_rate,
            m.epochs,
            self.steps_per_second,
            self.policy_lag,
            self.rejected_rollouts,
            self.stale_rollouts
        )
    }
}

fn progress_bar(cfg: &PpoConfig, quiet: bool) -> Option<indicatif::ProgressBar> {
    use std::io::IsTerminal;
    if quiet || !std::io::stdout().is_terminal() || cfg.max_env_steps == 0 {
        return None;
    }
    let bar = indicatif::ProgressBar::new(cfg.max_env_steps);
    let style = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{bar:30}] {pos}/{len} steps  {msg}",
    )
    .map(|s| s.progress_chars("=> "))
    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
    bar.set_style(style);
    Some(bar)
}

/// The counters of everything that happened to a run besides training: rollouts refused,
/// learner restarts, gradient steps skipped. Part of the checkpoint, so they survive a
/// restart of the learner.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RunCounters {
    /// Rollouts rejected as invalid, by reason.
    pub rejections: RejectionCounts,
    /// Rollouts dropped as older than max_policy_lag (valid, never trained on).
    pub stale_rollouts: u64,
    /// How many times the learner was restarted from a checkpoint (resumed).
    pub learner_restarts: u64,
    /// Gradient steps skipped because their loss or gradient was not finite.
    pub skipped_gradient_steps: u64,
    /// Refill requests sent: times a batch stopped filling and the actors were asked for
    /// more (see [`crate::refill`]). Absent from checkpoints written before it existed.
    #[serde(default)]
    pub refills: u64,
}

/// The latest evaluation and the update whose policy it judged.
#[derive(Debug, Clone, Copy)]
struct EvalPoint {
    update: u64,
    mean: f64,
    episodes: u64,
    complete: bool,
}

/// Counters and histories of one run.
pub struct RunLog {
    cfg: PpoConfig,
    start: Instant,
    /// Wall seconds already spent before this process (a resumed run).
    pub wall_offset: f64,
    pub updates: u64,
    pub env_steps: u64,
    pub episodes: u64,
    /// Return of every finished training episode, in order.
    pub train_returns: Vec<f64>,
    /// Mean of every evaluation, in order (for one that stopped early, the mean of the
    /// episodes it finished).
    pub test_returns: Vec<f64>,
    pub policy_losses: Vec<f64>,
    pub value_losses: Vec<f64>,
    pub last_eval: Option<EvalResult>,
    pub solved: bool,
    /// (updates, environment steps) of the policy judged solved, when that evaluation ran
    /// in the background while training went on; None when it is the last update.
    pub solved_at: Option<(u64, u64)>,
    pub counters: RunCounters,
    /// Where the learner's time went (summary.json's `timings`; not checkpointed).
    pub timings: crate::summary::Timings,
    csv: Option<BufWriter<File>>,
    /// The TensorBoard event files beside metrics.csv (same rows, x = environment steps).
    tensorboard: Option<proxima_tensorboard::EventWriter>,
    /// Rows not yet written: those from the update whose evaluation is still running on.
    pending_rows: std::collections::VecDeque<MetricsRow>,
    /// The update whose evaluation runs in the background, if one does.
    awaiting_eval: Option<u64>,
    latest_eval: Option<EvalPoint>,
    last_rate_mark: (f64, u64),
    quiet: bool,
    /// A progress bar over the step budget when stdout is a terminal; plain lines otherwise.
    bar: Option<indicatif::ProgressBar>,
}

impl RunLog {
    /// A log for `cfg`; with `metrics_csv`, appends rows there (writing the header when the
    /// file is new). `quiet` silences progress lines.
    pub fn new(cfg: &PpoConfig, metrics_csv: Option<&Path>, quiet: bool) -> std::io::Result<Self> {
        let csv = match metrics_csv {
            Some(path) => {
                let fresh = !path.exists() || std::fs::metadata(path)?.len() == 0;
                let f = std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(path)?;
                let mut w = BufWriter::new(f);
                if fresh {
                    writeln!(w, "{}", CSV_COLUMNS.join(","))?;
                    w.flush()?;
                }
                Some(w)
            }
            None => None,
        };
        Ok(Self {
            cfg: cfg.clone(),
            start: Instant::now(),
            wall_offset: 0.0,
            updates: 0,
            env_steps: 0,
            episodes: 0,
            train_returns: Vec::new(),
            test_returns: Vec::new(),
            policy_losses: Vec::new(),
            value_losses: Vec::new(),
            last_eval: None,
            solved: false,
            solved_at: None,
            counters: RunCounters::default(),
            csv,
            tensorboard: None,
            pending_rows: Default::default(),
            awaiting_eval: None,
            timings: crate::summary::Timings::starting_now(),
            latest_eval: None,
            last_rate_mark: (0.0, 0),
            quiet,
            bar: progress_bar(cfg, quiet),
        })
    }

    /// Writes every row from now on to TensorBoard's event files too.
    pub fn set_tensorboard(&mut self, writer: proxima_tensorboard::EventWriter) {
        self.tensorboard = Some(writer);
    }

    /// Continues the counters and histories of a checkpoint (a resumed run): this process is
    /// a restart of the learner.
    pub fn restore(&mut self, state: &crate::checkpoint::TrainingState) {
        self.wall_offset = state.wall_seconds;
        self.updates = state.updates;
        self.env_steps = state.env_steps;
        self.episodes = state.episodes;
        self.train_returns = state.train_returns.clone();
        self.test_returns = state.test_returns.clone();
        self.policy_losses = state.policy_losses.clone();
        self.value_losses = state.value_losses.clone();
        self.counters = state.counters.clone();
        self.counters.learner_restarts += 1;
        self.solved = false;
        self.last_rate_mark = (state.wall_seconds, state.env_steps);
        self.start = Instant::now();
    }

    /// Seconds since the run started (including earlier processes of a resumed run).
    pub fn wall_seconds(&self) -> f64 {
        self.wall_offset + self.start.elapsed().as_secs_f64()
    }

    /// Counts a trained-on rollout's (or episode's) steps and finished episodes. Only data
    /// that is trained on counts: it spends the budget and moves the schedule.
    pub fn add_experience(&mut self, steps: u64, returns: impl IntoIterator<Item = f64>) {
        self.env_steps += steps;
        for r in returns {
            self.train_returns.push(r);
            self.episodes += 1;
        }
    }

    /// Says that the policy of `update` (not yet recorded) is being evaluated in the
    /// background: its row, and every row after it, waits for that evaluation's result, so
    /// that `metrics.csv` records the evaluation against the update it judged.
    pub fn await_eval(&mut self, update: u64) {
        self.awaiting_eval = Some(update);
    }

    /// Whether rows wait for a background evaluation's result ([`Self::await_eval`]).
    pub fn awaits_eval(&self) -> bool {
        self.awaiting_eval.is_some()
    }

    /// Records the evaluation of `update`'s policy and decides whether the run is solved by
    /// the configured criterion. A partial evaluation (stopped early, below the threshold)
    /// is recorded with the mean of the episodes it finished.
    pub fn add_eval(&mut self, update: u64, eval: EvalResult) -> std::io::Result<()> {
        self.test_returns.push(eval.mean);
        self.solved = match self.cfg.solved_criterion {
            SolvedCriterion::GreedyMean => eval.solved(self.cfg.reward_threshold),
            // The tutorial takes the mean of however many test episodes there are, so one
            // lucky greedy episode after the first update would count; here the window
            // must be full.
            SolvedCriterion::RollingTestMean => {
                let n = self.cfg.n_trials as usize;
                self.test_returns.len() >= n
                    && rolling_mean(&self.test_returns, n) >= self.cfg.reward_threshold
            }
        };
        let point = EvalPoint {
            update,
            mean: eval.mean,
            episodes: eval.returns.len() as u64,
            complete: eval.complete,
        };
        self.latest_eval = Some(point);
        self.last_eval = Some(eval);
        let rolling = rolling_mean(&self.test_returns, self.cfg.n_trials as usize);
        for row in self.pending_rows.iter_mut().filter(|r| r.update >= update) {
            if row.update == update {
                fill_eval(row, &point);
            }
            row.test_return_rolling = rolling;
        }
        if self.awaiting_eval == Some(update) {
            self.awaiting_eval = None;
        }
        self.write_ready_rows()
    }

    /// Records one update's metrics (the counters must already include its steps), appends
    /// the CSV row and prints a progress line every print_interval updates; a row waits
    /// while an evaluation of its update or an earlier one is running (see [`Self::await_eval`]).
    pub fn add_update(&mut self, m: UpdateMetrics, policy_lag: f64) -> std::io::Result<()> {
        self.updates += 1;
        self.counters.skipped_gradient_steps += u64::from(m.skipped_steps);
        self.policy_losses.push(m.policy_loss);
        self.value_losses.push(m.value_loss);
        let now = self.wall_seconds();
        let (t0, s0) = self.last_rate_mark;
        let steps_per_second = if now > t0 {
            (self.env_steps - s0) as f64 / (now - t0)
        } else {
            0.0
        };
        self.last_rate_mark = (now, self.env_steps);
        let n = self.cfg.n_trials as usize;
        let mut row = MetricsRow {
            update: self.updates,
            env_steps: self.env_steps,
            episodes: self.episodes,
            wall_seconds: now,
            train_return_mean: rolling_mean(&self.train_returns, n),
            test_return: f64::NAN,
            test_episodes: 0,
            test_complete: 0,
            test_return_rolling: rolling_mean(&self.test_returns, n),
            update_metrics: m,
            steps_per_second,
            policy_lag,
            rejected_rollouts: self.counters.rejections.total(),
            stale_rollouts: self.counters.stale_rollouts,
        };
        if let Some(p) = self.latest_eval.filter(|p| p.update == row.update) {
            fill_eval(&mut row, &p);
        }
        if let Some(bar) = &self.bar {
            bar.set_position(self.env_steps);
            bar.set_message(format!(
                "update {} | train {:.1} | {:.0} steps/s",
                row.update, row.train_return_mean, steps_per_second
            ));
        }
        self.pending_rows.push_back(row);
        self.write_ready_rows()
    }

    /// Writes (and prints) every pending row that no running evaluation can still change.
    fn write_ready_rows(&mut self) -> std::io::Result<()> {
        while let Some(row) = self.pending_rows.front() {
            if self.awaiting_eval.is_some_and(|u| row.update >= u) {
                break;
            }
            let row = self.pending_rows.pop_front().expect("front exists");
            if let Some(w) = &mut self.csv {
                writeln!(w, "{}", row.csv_line())?;
            }
            if let Some(tb) = &mut self.tensorboard {
                tb.add_scalars(
                    row.env_steps as i64,
                    proxima_tensorboard::unix_time_now(),
                    &tensorboard_scalars(&row),
                )
                .map_err(std::io::Error::other)?;
            }
            if !self.quiet && row.update % self.cfg.print_interval as u64 == 0 {
                self.print(&self.progress_line(&row));
            }
        }
        if let Some(w) = &mut self.csv {
            w.flush()?;
        }
        Ok(())
    }

    /// Writes everything buffered, the TensorBoard files included (the end of a run).
    pub fn close_files(&mut self) -> std::io::Result<()> {
        self.flush_rows()?;
        if let Some(tb) = self.tensorboard.take() {
            tb.close().map_err(std::io::Error::other)?;
        }
        Ok(())
    }

    /// Writes every row still pending: the run ends, and an evaluation still running will
    /// not be recorded.
    pub fn flush_rows(&mut self) -> std::io::Result<()> {
        self.awaiting_eval = None;
        self.write_ready_rows()
    }

    /// Prints a line above the progress bar (or plainly without one).
    pub fn print(&self, line: &str) {
        match &self.bar {
            Some(bar) => bar.println(line),
            None => println!("{line}"),
        }
    }

    /// Removes the progress bar (before the final lines).
    pub fn finish_bar(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }

    /// The tutorial's progress line plus steps, throughput and lag.
    pub fn progress_line(&self, row: &MetricsRow) -> String {
        let n = self.cfg.n_trials as usize;
        let mean_abs = |xs: &[f64]| {
            let tail = &xs[xs.len().saturating_sub(n)..];
            tail.iter().map(|x| x.abs()).sum::<f64>() / tail.len().max(1) as f64
        };
        // NaN only before the first evaluation.
        let rolling = if row.test_return_rolling.is_nan() {
            "-".to_string()
        } else {
            format!("{:.1}", row.test_return_rolling)
        };
        format!(
            "Update: {:4} | Steps: {:7} | Mean Train Rewards: {:5.1} | Mean Test Rewards: {:>5} | Test: {:>14} | Mean Abs Policy Loss: {:5.2} | Mean Abs Value Loss: {:5.2} | {:7.0} steps/s | lag {:.2}",
            row.update,
            row.env_steps,
            row.train_return_mean,
            rolling,
            test_cell(row),
            mean_abs(&self.policy_losses),
            mean_abs(&self.value_losses),
            row.steps_per_second,
            row.policy_lag
        )
    }

    /// Whether to stop now, and why (checked after each update).
    pub fn stop_reason(&self) -> Option<StopReason> {
        let c = &self.cfg;
        if self.solved {
            Some(StopReason::Solved)
        } else if c.max_updates > 0 && self.updates >= c.max_updates {
            Some(StopReason::MaxUpdates)
        } else if c.max_env_steps > 0 && self.env_steps >= c.max_env_steps {
            Some(StopReason::MaxEnvSteps)
        } else if c.max_seconds > 0.0 && self.wall_seconds() >= c.max_seconds {
            Some(StopReason::MaxSeconds)
        } else {
            None
        }
    }

    /// The final line: when the threshold was reached, or why the run stopped.
    pub fn final_line(&self, reason: &StopReason) -> String {
        let eval = self
            .last_eval
            .as_ref()
            .map(|e| {
                if e.complete {
                    format!(
                        "last evaluation: mean {:.1} over {} greedy episodes",
                        e.mean,
                        e.returns.len()
                    )
                } else {
                    format!(
                        "last evaluation: stopped below the threshold, mean {:.1} over the {} episodes it finished",
                        e.mean,
                        e.returns.len()
                    )
                }
            })
            .unwrap_or_else(|| "no evaluation yet".into());
        match reason {
            StopReason::Solved => {
                let (updates, steps) = self.solved_at.unwrap_or((self.updates, self.env_steps));
                format!(
                    "Reached reward threshold {} in {updates} updates, {steps} environment steps, {:.2} s ({eval})",
                    self.cfg.reward_threshold,
                    self.wall_seconds()
                )
            }
            other => format!(
                "Stopped ({other}) after {} updates, {} environment steps, {:.2} s, not solved ({eval})",
                self.updates,
                self.env_steps,
                self.wall_seconds()
            ),
        }
    }
}

fn fill_eval(row: &mut MetricsRow, p: &EvalPoint) {
    row.test_return = p.mean;
    row.test_episodes = p.episodes;
    row.test_complete = p.complete as u8;
}

/// The evaluation of a row's update for the progress line: `483.0`, `212.4 (12 ep)` for a
/// partial one, `-` when that update was not evaluated.
fn test_cell(row: &MetricsRow) -> String {
    if row.test_episodes == 0 {
        "-".into()
    } else if row.test_complete == 1 {
        format!("{:.1}", row.test_return)
    } else {
        format!("{:.1} ({} ep)", row.test_return, row.test_episodes)
    }
}
