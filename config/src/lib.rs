//! The configuration of a training run: every hyperparameter in one type, [`PpoConfig`],
//! with two presets, TOML and flag overrides, and validation. libtorch-free, so `launch`
//! checks a configuration without loading libtorch.
//!
//! # Layout
//! - [`PpoConfig`], [`PpoOverrides`], [`effective_config`]: the configuration and how it is built.
//! - the option enums ([`AdvantageKind`], [`ValueLossKind`], [`Reduction`], [`AdvantageNorm`],
//!   [`SolvedCriterion`], [`Preset`]) and [`DeviceSpec`].
//! - [`files`]: the names of the files of a run directory.
//! - [`python_env`]: [`EnvDescription`], an environment only Python has, as
//!   `python -m proxima_actor.describe` describes it.
//!
//!
//! The list of fields is written once, in [`define_config!`]: each field's one-line doc is
//! both its documentation and its `--help` text; the macro also generates
//! [`PpoOverrides`] (every field optional) for command-line flags and TOML files, which are
//! laid over a preset in that order: preset, then file, then flags.

pub mod python_env;
pub use python_env::EnvDescription;

use proxima_policy::{ActionDistribution, Activation, InitScheme, PolicyArch};
use serde::{Deserialize, Serialize};
use std::str::FromStr;

macro_rules! string_enum {
    ($(#[$m:meta])* $name:ident { $($variant:ident = $text:literal),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
        pub enum $name { $(#[serde(rename = $text)] $variant),+ }
        impl FromStr for $name {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                match s {
                    $($text => Ok(Self::$variant),)+
                    other => Err(format!("'{}' is not one of: {}", other, [$($text),+].join(", "))),
                }
            }
        }
        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(match self { $(Self::$variant => $text),+ })
            }
        }
    };
}

string_enum!(
    /// How returns and advantages are computed.
    AdvantageKind { Gae = "gae", EpisodeReturns = "episode_returns" }
);
string_enum!(
    /// The value-function loss.
    ValueLossKind { SmoothL1 = "smooth_l1", Mse = "mse" }
);
string_enum!(
    /// How a per-sample loss becomes the minibatch's scalar.
    Reduction { Sum = "sum", Mean = "mean" }
);
string_enum!(
    /// Where advantages are normalised to zero mean and unit standard deviation.
    AdvantageNorm { Off = "off", Batch = "batch", Minibatch = "minibatch" }
);
string_enum!(
    /// When a run counts as solved.
    SolvedCriterion { GreedyMean = "greedy_mean", RollingTestMean = "rolling_test_mean" }
);
string_enum!(
    /// A named starting point for every hyperparameter.
    Preset { Fast = "fast", Seed = "seed" }
);

macro_rules! define_config {
    ($( $(#[doc = $doc:literal])+ $name:ident : $ty:ty ),+ $(,)?) => {
        /// Every hyperparameter of a run. Build it with [`PpoConfig::preset`], then
        /// [`PpoConfig::apply`] a TOML file's and the flags' [`PpoOverrides`], then
        /// [`PpoConfig::validate`].
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct PpoConfig { $( $(#[doc = $doc])+ pub $name: $ty, )+ }

        /// The same fields, each optional: what a TOML file or the command line sets.
        #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, clap::Args)]
        #[serde(deny_unknown_fields)]
        pub struct PpoOverrides {
            $( $(#[doc = $doc])+ #[arg(long, help_heading = "Hyperparameters")] pub $name: Option<$ty>, )+
        }

        impl PpoConfig {
            /// Lays `o` over `self`: every field `o` sets replaces this one.
            pub fn apply(&mut self, o: &PpoOverrides) {
                $( if let Some(v) = &o.$name { self.$name = v.clone(); } )+
            }
        }
    };
}

define_config! {
    /// Environment id (Gymnasium's name)
    env_id: String,
    /// Seed of every random generator of the run (actor i derives its own from it)
    seed: u64,
    /// Device of the learner's network: cpu, cuda or cuda:N
    device: String,
    /// Environments stepped together by each actor
    num_envs: u32,
    /// Steps per environment in one rollout (T)
    rollout_steps: u32,
    /// Environment steps in the batch of one update (a multiple of num_envs * rollout_steps)
    batch_steps: u32,
    /// Returns and advantages: gae, or episode_returns (the tutorial's normalised discounted returns, one whole episode per update)
    advantage: AdvantageKind,
    /// Discount factor gamma
    discount_factor: f64,
    /// GAE lambda
    gae_lambda: f64,
    /// Epochs over each batch (the tutorial's PPO_STEPS)
    ppo_steps: u32,
    /// Minibatch size of one gradient step (the tutorial's BATCH_SIZE)
    batch_size: u32,
    /// Shuffle the batch before each epoch
    shuffle: bool,
    /// Clip range of the probability ratio, epsilon
    epsilon: f64,
    /// Weight of the entropy bonus
    entropy_coefficient: f64,
    /// Weight of the value loss in the total loss
    value_coefficient: f64,
    /// Value loss: smooth_l1 (the tutorial's) or mse
    value_loss: ValueLossKind,
    /// Clip the value prediction to within epsilon of its value before the update
    clip_value_loss: bool,
    /// Reduction of the policy loss over a minibatch: sum (the tutorial's) or mean
    policy_loss_reduction: Reduction,
    /// Reduction of the value loss over a minibatch: sum or mean (the tutorial's smooth L1 is a mean)
    value_loss_reduction: Reduction,
    /// Advantage normalisation: off, batch or minibatch
    normalize_advantages: AdvantageNorm,
    /// Adam learning rate
    learning_rate: f64,
    /// Adam epsilon
    adam_epsilon: f64,
    /// Anneal the learning rate linearly to zero over max_env_steps
    anneal_lr: bool,
    /// Clip the global gradient norm to this value (0 = off)
    max_grad_norm: f64,
    /// Stop an update's epochs early once the approximate KL exceeds this (0 = off)
    target_kl: f64,
    /// Width of the hidden layers
    hidden_dimensions: usize,
    /// Hidden activation: relu or tanh
    activation: Activation,
    /// Dropout after each hidden activation while training
    dropout: f64,
    /// One backbone with policy and value heads instead of two networks
    shared_backbone: bool,
    /// Weight initialisation: torch_default or orthogonal
    init: InitScheme,
    /// Initial log standard deviation of a Gaussian policy (continuous actions)
    log_std_init: f64,
    /// Normalise observations by running mean and variance (part of the policy, saved with it)
    normalize_observations: bool,
    /// Scale rewards by the running standard deviation of the discounted return
    normalize_rewards: bool,
    /// Mean return at which the task counts as solved (default: the environment's, e.g. 475 for CartPole-v1)
    reward_threshold: f64,
    /// Solved when: greedy_mean (greedy mean over eval_episodes fresh episodes) or rolling_test_mean (the tutorial's mean of the last n_trials test episodes)
    solved_criterion: SolvedCriterion,
    /// Fresh greedy episodes per evaluation
    eval_episodes: u32,
    /// Updates between evaluations
    eval_interval: u32,
    /// Further fresh greedy episodes that must also average the threshold before a greedy_mean run counts as solved (0 = none)
    confirm_episodes: u32,
    /// Stop an evaluation once the threshold is out of reach (faster; its mean is then not recorded)
    eval_early_stop: bool,
    /// Window of the rolling means of train and test returns (the tutorial's N_TRIALS)
    n_trials: u32,
    /// Stop after this many updates (0 = no limit; the tutorial's MAX_EPISODES with one episode per update)
    max_updates: u64,
    /// Stop after this many environment steps (0 = no limit); also the horizon of anneal_lr
    max_env_steps: u64,
    /// Stop after this many seconds of training (0 = no limit)
    max_seconds: f64,
    /// Updates between progress lines
    print_interval: u32,
    /// Synchronous mode: every update uses rollouts of the newest policy version only
    synchronous: bool,
    /// Asynchronous mode: oldest accepted rollout, in policy versions behind the learner
    max_policy_lag: u32,
    /// Updates between checkpoints (0 = only at the end)
    checkpoint_interval: u32,
}

impl PpoConfig {
    /// The named preset, for CartPole-v1.
    pub fn preset(p: Preset) -> Self {
        match p {
            Preset::Fast => Self::fast(),
            Preset::Seed => Self::seed(),
        }
    }

    /// The named preset for environment `env_id`: `fast` has settings of its own for each
    /// classic-control task (chosen by measurement; README: "Presets per environment"),
    /// `seed` is the tutorial's algorithm whatever the task. The solved threshold is the
    /// environment's (Gymnasium's `reward_threshold`; -200 for Pendulum-v1, which has
    /// none). An id the registry does not know gets CartPole-v1's settings, and validation
    /// names the problem.
    pub fn preset_for(p: Preset, env_id: &str) -> Self {
        let mut c = Self::preset(p);
        c.env_id = env_id.to_string();
        if let Ok(env) = proxima_envs::make(env_id) {
            c.reward_threshold = env.spec().reward_threshold;
        }
        if p == Preset::Fast {
            c.tune_for_env();
        }
        c
    }

    /// The fast preset's per-environment settings (CartPole-v1 keeps the base ones).
    fn tune_for_env(&mut self) {
        match self.env_id.as_str() {
            "Acrobot-v1" => {
                self.num_envs = 16;
                self.rollout_steps = 64;
                // One rollout per actor per update: twice as many updates per environment
                // step as batch 4096, and reward scaling plus a small entropy bonus keep
                // them from collapsing (median 10,240 steps over seeds 101-110 and 201-210,
                // 98,304 before; README: "Presets per environment").
                self.batch_steps = 2048;
                self.batch_size = 256;
                self.gae_lambda = 0.94;
                self.learning_rate = 1e-3;
                self.entropy_coefficient = 0.02;
                self.normalize_observations = true;
                self.normalize_rewards = true;
                self.max_env_steps = 1_000_000;
            }
            "MountainCar-v0" => {
                self.num_envs = 16;
                self.rollout_steps = 16;
                self.batch_steps = 1024;
                self.batch_size = 256;
                self.gae_lambda = 0.98;
                self.learning_rate = 1e-3;
                self.entropy_coefficient = 0.0;
                self.normalize_observations = true;
                self.max_env_steps = 1_000_000;
            }
            "MountainCarContinuous-v0" => {
                self.num_envs = 8;
                self.rollout_steps = 64;
                self.batch_steps = 1024;
                self.batch_size = 256;
                self.discount_factor = 0.999;
                self.gae_lambda = 0.9;
                self.learning_rate = 1e-3;
                self.normalize_observations = true;
                self.normalize_rewards = true;
                self.log_std_init = 0.0;
                self.max_env_steps = 200_000;
            }
            "Pendulum-v1" => {
                self.num_envs = 8;
                self.rollout_steps = 128;
                // Batch 1024 in minibatches of 128, hidden layers of 32: with the fused
                // Gaussian step a gradient step costs about its multiply-adds, and this needs
                // ~35% fewer environment steps than batch 2048 in minibatches of 512 with
                // hidden layers of 64, at a quarter of the multiply-adds per sample (median
                // 33,792 steps over 54 runs of seeds 201-240, all solved, 2 above 100k; 8
                // epochs: 5 of 42 above 100k; README: "Presets per environment").
                self.hidden_dimensions = 32;
                self.batch_steps = 1024;
                self.batch_size = 128;
                self.ppo_steps = 10;
                self.anneal_lr = false;
                // Pendulum's returns vary by ~130 per episode and the run stops at the first
                // evaluation that passes: a confirmation of 1000 further episodes keeps the
                // kept policy's true mean at the threshold, not just its lucky estimate.
                self.confirm_episodes = 1000;
                // 0.95, not the zoo's 0.9: without gSDE's state-dependent exploration the
                // 0.9 policies stalled near -220 for some seeds (median 69,632 steps and one
                // of 532,480 over seeds 101-105; 0.95 with these settings: 51,200, at most
                // 79,872, over seeds 101-110 and 201-210; README: "Presets per environment").
                self.discount_factor = 0.95;
                self.gae_lambda = 0.95;
                self.learning_rate = 2e-3;
                self.normalize_observations = true;
                self.normalize_rewards = true;
                self.log_std_init = 0.0;
                self.max_env_steps = 1_000_000;
            }
            _ => {}
        }
    }

    /// The tutorial's algorithm and hyperparameters: one whole episode per update,
    /// normalised discounted returns, advantage = return - value, 8 epochs over unshuffled
    /// minibatches of 128, summed policy loss, smooth L1 value loss, Adam at 1e-3, dropout
    /// 0.2, solved when the last 100 greedy test episodes average 475.
    pub fn seed() -> Self {
        Self {
            env_id: "CartPole-v1".into(),
            seed: 1,
            device: "cpu".into(),
            num_envs: 1,
            rollout_steps: 500,
            batch_steps: 500,
            advantage: AdvantageKind::EpisodeReturns,
            discount_factor: 0.99,
            gae_lambda: 1.0,
            ppo_steps: 8,
            batch_size: 128,
            shuffle: false,
            epsilon: 0.2,
            entropy_coefficient: 0.01,
            value_coefficient: 1.0,
            value_loss: ValueLossKind::SmoothL1,
            clip_value_loss: false,
            policy_loss_reduction: Reduction::Sum,
            value_loss_reduction: Reduction::Mean,
            normalize_advantages: AdvantageNorm::Batch,
            learning_rate: 1e-3,
            adam_epsilon: 1e-8,
            anneal_lr: false,
            max_grad_norm: 0.0,
            target_kl: 0.0,
            hidden_dimensions: 64,
            activation: Activation::Relu,
            dropout: 0.2,
            shared_backbone: false,
            init: InitScheme::TorchDefault,
            log_std_init: 0.0,
            normalize_observations: false,
            normalize_rewards: false,
            reward_threshold: 475.0,
            solved_criterion: SolvedCriterion::RollingTestMean,
            eval_episodes: 1,
            eval_interval: 1,
            confirm_episodes: 0,
            eval_early_stop: false,
            n_trials: 100,
            max_updates: 500,
            max_env_steps: 0,
            max_seconds: 0.0,
            print_interval: 10,
            synchronous: true,
            max_policy_lag: 0,
            checkpoint_interval: 0,
        }
    }

    /// The default: a modern PPO tuned for wall-clock seconds to solved on a 2-core machine
    /// (README: how it was chosen).
    pub fn fast() -> Self {
        Self {
            num_envs: 8,
            rollout_steps: 64,
            batch_steps: 1024,
            advantage: AdvantageKind::Gae,
            discount_factor: 0.99,
            gae_lambda: 0.95,
            // 8 epochs need ~40% fewer environment steps but ~7% more seconds to solved
            // with the closed-form gradient (README: how the preset was chosen).
            ppo_steps: 4,
            batch_size: 128,
            shuffle: true,
            epsilon: 0.2,
            entropy_coefficient: 0.0,
            value_coefficient: 0.5,
            value_loss: ValueLossKind::Mse,
            clip_value_loss: false,
            policy_loss_reduction: Reduction::Mean,
            value_loss_reduction: Reduction::Mean,
            normalize_advantages: AdvantageNorm::Minibatch,
            learning_rate: 2.5e-3,
            adam_epsilon: 1e-5,
            anneal_lr: true,
            max_grad_norm: 0.5,
            target_kl: 0.0,
            hidden_dimensions: 64,
            activation: Activation::Tanh,
            dropout: 0.0,
            shared_backbone: false,
            init: InitScheme::Orthogonal,
            log_std_init: 0.0,
            normalize_observations: false,
            normalize_rewards: false,
            solved_criterion: SolvedCriterion::GreedyMean,
            eval_episodes: 100,
            eval_interval: 1,
            confirm_episodes: 300,
            eval_early_stop: true,
            max_updates: 0,
            max_env_steps: 100_000,
            max_seconds: 0.0,
            print_interval: 5,
            synchronous: false,
            // Collection takes about a millisecond of an update's ~15-20: overlapping it with
            // training gains little, and training on one-version-old data cost ~40% more
            // steps to solve in measurements. Actors still run asynchronously.
            max_policy_lag: 0,
            checkpoint_interval: 10,
            ..Self::seed()
        }
    }

    /// Reads a TOML file of overrides (any subset of the fields; unknown keys are errors).
    pub fn overrides_from_toml(text: &str) -> Result<PpoOverrides, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    /// The effective configuration as TOML (saved beside the metrics of a run).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("PpoConfig serialises to TOML")
    }

    /// Segments (rollouts of `num_envs * rollout_steps` steps) in one batch.
    pub fn segments_per_batch(&self) -> u32 {
        self.batch_steps / (self.num_envs * self.rollout_steps).max(1)
    }

    /// The network this configuration asks for, on an environment's spaces.
    pub fn policy_arch(&self, obs_dim: usize, action: ActionDistribution) -> PolicyArch {
        PolicyArch {
            obs_dim,
            action,
            hidden: self.hidden_dimensions,
            activation: self.activation,
            dropout: self.dropout,
            shared_backbone: self.shared_backbone,
            init: self.init,
            log_std_init: self.log_std_init,
            normalize_observations: self.normalize_observations,
        }
    }

    /// Checks every value up front; the message names the field, the value and what is allowed.
    pub fn validate(&self) -> Result<(), String> {
        self.validate_for(None)
    }

    /// [`Self::validate`] for a run on `python_env` when given (an environment only Python
    /// has: its id need not be one `proxima_envs` knows, and only actors can step it).
    pub fn validate_for(&self, python_env: Option<&EnvDescription>) -> Result<(), String> {
        fn check(ok: bool, msg: impl FnOnce() -> String) -> Result<(), String> {
            if ok {
                Ok(())
            } else {
                Err(msg())
            }
        }
        if let Some(d) = python_env {
            check(d.env_id == self.env_id, || {
                format!(
                    "env_id '{}' is not the described environment '{}'",
                    self.env_id, d.env_id
                )
            })?;
            check(self.advantage != AdvantageKind::EpisodeReturns, || {
                format!(
                    "{} is a Python environment, stepped only by Python actors; advantage \
                     episode_returns trains inside the learner (use gae, the fast preset's)",
                    self.env_id
                )
            })?;
        }
        check(
            python_env.is_some() || proxima_envs::is_known(&self.env_id),
            || {
                format!(
                    "env_id '{}' is not known; available: {}",
                    self.env_id,
                    proxima_envs::known_envs().join(", ")
                )
            },
        )?;
        check(parse_device(&self.device).is_ok(), || {
            format!("device '{}' is not cpu, cuda or cuda:N", self.device)
        })?;
        check(self.num_envs >= 1 && self.num_envs <= 4096, || {
            format!("num_envs must be in 1..=4096, got {}", self.num_envs)
        })?;
        check(
            self.rollout_steps >= 1 && self.rollout_steps <= 4096,
            || {
                format!(
                    "rollout_steps must be in 1..=4096, got {}",
                    self.rollout_steps
                )
            },
        )?;
        let seg = self.num_envs * self.rollout_steps;
        if self.advantage == AdvantageKind::Gae {
            check(
                self.batch_steps >= seg && self.batch_steps % seg == 0,
                || {
                    format!(
                    "batch_steps ({}) must be a positive multiple of num_envs * rollout_steps ({} * {} = {seg})",
                    self.batch_steps, self.num_envs, self.rollout_steps
                )
                },
            )?;
            check(self.batch_size as u64 <= self.batch_steps as u64, || {
                format!(
                    "batch_size (minibatch, {}) is larger than the batch (batch_steps = {})",
                    self.batch_size, self.batch_steps
                )
            })?;
        }
        check(self.batch_size >= 1, || {
            "batch_size must be at least 1".into()
        })?;
        check((0.0..=1.0).contains(&self.discount_factor), || {
            format!(
                "discount_factor must be in [0, 1], got {}",
                self.discount_factor
            )
        })?;
        check((0.0..=1.0).contains(&self.gae_lambda), || {
            format!("gae_lambda must be in [0, 1], got {}", self.gae_lambda)
        })?;
        check(self.ppo_steps >= 1, || {
            "ppo_steps must be at least 1".into()
        })?;
        check(self.epsilon > 0.0 && self.epsilon < 1.0, || {
            format!(
                "epsilon (clip range) must be in (0, 1), got {}",
                self.epsilon
            )
        })?;
        check(
            self.entropy_coefficient >= 0.0 && self.entropy_coefficient.is_finite(),
            || {
                format!(
                    "entropy_coefficient must be >= 0, got {}",
                    self.entropy_coefficient
                )
            },
        )?;
        check(
            self.value_coefficient >= 0.0 && self.value_coefficient.is_finite(),
            || {
                format!(
                    "value_coefficient must be >= 0, got {}",
                    self.value_coefficient
                )
            },
        )?;
        check(self.learning_rate > 0.0 && self.learning_rate < 1.0, || {
            format!(
                "learning_rate must be in (0, 1), got {}",
                self.learning_rate
            )
        })?;
        check(self.adam_epsilon > 0.0 && self.adam_epsilon < 1.0, || {
            format!("adam_epsilon must be in (0, 1), got {}", self.adam_epsilon)
        })?;
        check(
            self.max_grad_norm >= 0.0 && self.max_grad_norm.is_finite(),
            || {
                format!(
                    "max_grad_norm must be >= 0 (0 = off), got {}",
                    self.max_grad_norm
                )
            },
        )?;
        check(self.target_kl >= 0.0 && self.target_kl.is_finite(), || {
            format!("target_kl must be >= 0 (0 = off), got {}", self.target_kl)
        })?;
        check(!(self.anneal_lr && self.max_env_steps == 0), || {
            "anneal_lr needs max_env_steps > 0 (the horizon of the schedule)".into()
        })?;
        check(self.reward_threshold.is_finite(), || {
            "reward_threshold must be finite".into()
        })?;
        check(
            self.eval_episodes >= 1 && self.eval_episodes <= 10_000,
            || {
                format!(
                    "eval_episodes must be in 1..=10000, got {}",
                    self.eval_episodes
                )
            },
        )?;
        check(self.eval_interval >= 1, || {
            "eval_interval must be at least 1".into()
        })?;
        check(self.confirm_episodes <= 100_000, || {
            format!(
                "confirm_episodes must be at most 100000, got {}",
                self.confirm_episodes
            )
        })?;
        check(self.n_trials >= 1, || "n_trials must be at least 1".into())?;
        check(
            self.max_seconds >= 0.0 && self.max_seconds.is_finite(),
            || format!("max_seconds must be >= 0, got {}", self.max_seconds),
        )?;
        check(self.print_interval >= 1, || {
            "print_interval must be at least 1".into()
        })?;
        check(!(self.synchronous && self.max_policy_lag > 0), || {
            "synchronous mode uses only the newest policy version: set max_policy_lag = 0 or synchronous = false".into()
        })?;
        // The network options alone (the environment's sizes come later).
        self.policy_arch(1, ActionDistribution::Categorical { num_actions: 2 })
            .validate()
    }
}

/// The effective configuration of a run: the preset, then the TOML file, then the flags;
/// validated. The error is one line naming the problem.
pub fn effective_config(
    preset: Preset,
    file: Option<&std::path::Path>,
    flags: &PpoOverrides,
) -> Result<PpoConfig, String> {
    effective_config_for(preset, file, flags, None)
}

/// The overrides of a TOML file.
fn read_overrides(file: Option<&std::path::Path>) -> Result<Option<PpoOverrides>, String> {
    let Some(path) = file else { return Ok(None) };
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read config file {}: {e}", path.display()))?;
    PpoConfig::overrides_from_toml(&text)
        .map(Some)
        .map_err(|e| {
            format!(
                "config file {}: {}",
                path.display(),
                e.trim().replace('\n', " ")
            )
        })
}

/// The environment a run asks for: the flags', else the file's, else the preset's.
pub fn requested_env_id(
    preset: Preset,
    file: Option<&std::path::Path>,
    flags: &PpoOverrides,
) -> Result<String, String> {
    let from_file = read_overrides(file)?;
    Ok(flags
        .env_id
        .clone()
        .or_else(|| from_file.and_then(|o| o.env_id))
        .unwrap_or_else(|| PpoConfig::preset(preset).env_id))
}

/// [`effective_config`] for a run on `python_env` when given (an environment only Python
/// has): its threshold is the description's unless the file or the flags set one, and one
/// must be set when the environment declares none.
pub fn effective_config_for(
    preset: Preset,
    file: Option<&std::path::Path>,
    flags: &PpoOverrides,
    python_env: Option<&EnvDescription>,
) -> Result<PpoConfig, String> {
    let from_file = read_overrides(file)?;
    // The environment picks the preset's settings; the file and the flags go over them.
    let env_id = flags
        .env_id
        .clone()
        .or_else(|| from_file.as_ref().and_then(|o| o.env_id.clone()))
        .unwrap_or_else(|| PpoConfig::preset(preset).env_id);
    let mut cfg = PpoConfig::preset_for(preset, &env_id);
    if let Some(d) = python_env {
        let set_elsewhere = flags.reward_threshold.is_some()
            || from_file
                .as_ref()
                .is_some_and(|o| o.reward_threshold.is_some());
        match d.reward_threshold {
            Some(t) => cfg.reward_threshold = t,
            None if !set_elsewhere => {
                return Err(format!(
                    "{} declares no reward_threshold; say when it is solved with \
                     --reward-threshold R",
                    d.env_id
                ))
            }
            None => {}
        }
    }
    if let Some(o) = &from_file {
        cfg.apply(o);
    }
    cfg.apply(flags);
    cfg.validate_for(python_env)
        .map_err(|e| format!("invalid configuration: {e}"))?;
    Ok(cfg)
}

/// Where the learner's network lives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceSpec {
    Cpu,
    /// CUDA device index.
    Cuda(usize),
}

/// Parses `cpu`, `cuda` or `cuda:N`.
pub fn parse_device(s: &str) -> Result<DeviceSpec, String> {
    match s {
        "cpu" => Ok(DeviceSpec::Cpu),
        "cuda" => Ok(DeviceSpec::Cuda(0)),
        _ => s
            .strip_prefix("cuda:")
            .and_then(|n| n.parse::<usize>().ok())
            .map(DeviceSpec::Cuda)
            .ok_or_else(|| format!("device '{s}' is not cpu, cuda or cuda:N")),
    }
}

/// The files of a run directory.
pub mod files {
    /// The effective configuration (TOML).
    pub const CONFIG_FILE: &str = "config.toml";
    /// One row per update.
    pub const METRICS_FILE: &str = "metrics.csv";
    /// The machine-readable result.
    pub const SUMMARY_FILE: &str = "summary.json";
    /// The last checkpoint (a folder).
    pub const CHECKPOINT_DIR: &str = "checkpoint";
    /// The counters inside the checkpoint folder.
    pub const STATE_FILE: &str = "state.json";
    /// TensorBoard's event files (the same rows as the metrics file).
    pub const TENSORBOARD_DIR: &str = "tensorboard";
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid() {
        PpoConfig::fast().validate().unwrap();
        PpoConfig::seed().validate().unwrap();
    }

    #[test]
    fn seed_preset_has_the_tutorial_hyperparameters() {
        let c = PpoConfig::seed();
        assert_eq!(
            (
                c.discount_factor,
                c.ppo_steps,
                c.epsilon,
                c.entropy_coefficient
            ),
            (0.99, 8, 0.2, 0.01)
        );
        assert_eq!(
            (
                c.hidden_dimensions,
                c.dropout,
                c.learning_rate,
                c.batch_size
            ),
            (64, 0.2, 0.001, 128)
        );
        assert_eq!(
            (c.n_trials, c.reward_threshold, c.max_updates),
            (100, 475.0, 500)
        );
        assert_eq!(c.advantage, AdvantageKind::EpisodeReturns);
    }

    #[test]
    fn toml_then_flags_override_the_preset() {
        let mut c = PpoConfig::fast();
        let file = PpoConfig::overrides_from_toml("learning_rate = 0.01\nactivation = \"relu\"\n")
            .unwrap();
        c.apply(&file);
        assert_eq!(c.learning_rate, 0.01);
        assert_eq!(c.activation, Activation::Relu);
        c.apply(&PpoOverrides {
            learning_rate: Some(0.02),
            ..Default::default()
        });
        assert_eq!(c.learning_rate, 0.02);
        // The effective config round-trips through TOML.
        let back: PpoConfig = toml::from_str(&c.to_toml()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn unknown_toml_keys_are_errors() {
        let e = PpoConfig::overrides_from_toml("learnin_rate = 0.01").unwrap_err();
        assert!(e.contains("learnin_rate"), "{e}");
    }

    #[test]
    fn nonsense_values_are_refused_with_the_field_name() {
        let cases: Vec<(fn(&mut PpoConfig), &str)> = vec![
            (|c| c.learning_rate = -1e-3, "learning_rate"),
            (|c| c.epsilon = 1.5, "epsilon"),
            (|c| c.epsilon = 0.0, "epsilon"),
            (|c| c.batch_size = 4096, "batch_size"),
            (|c| c.batch_steps = 1000, "batch_steps"),
            (|c| c.discount_factor = 1.1, "discount_factor"),
            (|c| c.dropout = 1.0, "dropout"),
            (|c| c.env_id = "Nope-v0".into(), "env_id"),
            (|c| c.device = "tpu".into(), "device"),
            (|c| c.entropy_coefficient = -0.1, "entropy_coefficient"),
        ];
        for (mutate, field) in cases {
            let mut c = PpoConfig::fast();
            mutate(&mut c);
            let e = c.validate().unwrap_err();
            assert!(e.contains(field), "expected '{field}' in '{e}'");
        }
    }
}
