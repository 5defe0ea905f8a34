//! Architecture options and the fixed, documented parameter order.

use serde::{Deserialize, Serialize};

/// Non-linearity after each hidden layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `max(0, x)`: the tutorial's choice.
    Relu,
    /// `tanh(x)`: the usual choice of PPO implementations for classic control.
    Tanh,
}

impl std::str::FromStr for Activation {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "relu" => Ok(Self::Relu),
            "tanh" => Ok(Self::Tanh),
            other => Err(format!(
                "unknown activation '{other}': use 'relu' or 'tanh'"
            )),
        }
    }
}

/// How the parameters are initialised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitScheme {
    /// PyTorch's `nn.Linear` default: weights and biases uniform in
    /// `[-1/sqrt(fan_in), 1/sqrt(fan_in)]` (what the tutorial gets without asking).
    TorchDefault,
    /// Orthogonal weights with gain sqrt(2) for hidden layers, 0.01 for the policy head and
    /// 1 for the value head; zero biases (the usual PPO choice).
    Orthogonal,
}

impl std::str::FromStr for InitScheme {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "torch_default" | "torch-default" => Ok(Self::TorchDefault),
            "orthogonal" => Ok(Self::Orthogonal),
            other => Err(format!(
                "unknown init '{other}': use 'torch_default' or 'orthogonal'"
            )),
        }
    }
}

/// What turns the actor head's outputs into actions: the action distribution, chosen by
/// the environment's action space. Its math on the host is in [`crate::distribution`]; the
/// learner has the same in libtorch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ActionDistribution {
    /// `Categorical(softmax(logits))` over `num_actions` actions (a Gymnasium `Discrete(n)`):
    /// the head outputs the logits.
    Categorical { num_actions: usize },
    /// A diagonal Gaussian over `action_dim` components (a Gymnasium `Box`): the head
    /// outputs the mean, the log standard deviation is a parameter of its own that does not
    /// depend on the observation (CleanRL's and Stable-Baselines3's default).
    DiagGaussian { action_dim: usize },
}

impl ActionDistribution {
    /// Outputs of the actor head: logits, or the mean.
    pub fn head_outputs(&self) -> usize {
        match *self {
            Self::Categorical { num_actions } => num_actions,
            Self::DiagGaussian { action_dim } => action_dim,
        }
    }

    /// Length of one row of distribution parameters, what a forward pass gives per
    /// observation: the logits, or the mean followed by the log-std.
    pub fn param_dim(&self) -> usize {
        match *self {
            Self::Categorical { num_actions } => num_actions,
            Self::DiagGaussian { action_dim } => 2 * action_dim,
        }
    }

    /// Values one action takes in a flat buffer: 1 (the index, as f32) or `action_dim`.
    pub fn action_dim(&self) -> usize {
        match *self {
            Self::Categorical { .. } => 1,
            Self::DiagGaussian { action_dim } => action_dim,
        }
    }

    /// Whether actions are discrete indices.
    pub fn is_discrete(&self) -> bool {
        matches!(self, Self::Categorical { .. })
    }
}

impl std::fmt::Display for ActionDistribution {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Categorical { num_actions } => {
                write!(f, "categorical over {num_actions} actions")
            }
            Self::DiagGaussian { action_dim } => {
                write!(f, "diagonal Gaussian over {action_dim} dimensions")
            }
        }
    }
}

/// Where each linear layer's weight sits in [`PolicyArch::layout`] (its bias is the next
/// entry): hidden layer 1, hidden layer 2 and the head of the actor and of the critic. With
/// a shared backbone both trunks name the same two hidden layers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LayerIndices {
    pub actor: [usize; 3],
    pub critic: [usize; 3],
    /// The Gaussian's log-std parameter, `[action_dim]` (none for a categorical policy).
    pub log_std: Option<usize>,
    /// The observation statistics `obs_rms.mean` (this index), `.var` (+1) and `.count` (+2),
    /// when the policy normalises observations. Not trained: their gradient is zero.
    pub obs_rms: Option<usize>,
}

impl LayerIndices {
    /// Whether the actor and the critic share their hidden layers.
    pub fn shared(&self) -> bool {
        self.actor[0] == self.critic[0]
    }
}

/// Everything needed to build the network; travels in the run spec as JSON and is saved
/// beside every checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyArch {
    /// Length of one observation.
    pub obs_dim: usize,
    /// The action distribution (and so the actor head's width).
    pub action: ActionDistribution,
    /// Width of both hidden layers.
    pub hidden: usize,
    pub activation: Activation,
    /// Dropout probability after each hidden activation while training (0 = none).
    pub dropout: f64,
    /// One backbone with a policy head and a value head, instead of two separate networks.
    pub shared_backbone: bool,
    pub init: InitScheme,
    /// Initial value of every component of the Gaussian's log-std (unused when categorical).
    #[serde(default)]
    pub log_std_init: f64,
    /// The policy normalises each observation by running statistics before its first layer:
    /// `clip((obs - mean) / sqrt(var + 1e-8), -10, 10)` (Stable-Baselines3's `VecNormalize`
    /// and CleanRL's `NormalizeObservation`). The statistics are the last, non-trainable
    /// entries of the parameters (`obs_rms.mean`, `obs_rms.var`, `obs_rms.count`): they
    /// travel with the weights, are saved with them and are frozen in every snapshot.
    #[serde(default)]
    pub normalize_observations: bool,
}

/// `epsilon` added to the variance before its square root in observation normalisation.
pub const OBS_NORM_EPSILON: f64 = 1e-8;
/// Normalised observations are clipped to `[-OBS_NORM_CLIP, OBS_NORM_CLIP]`.
pub const OBS_NORM_CLIP: f64 = 10.0;
/// Initial `obs_rms.count`: a tiny prior weight, so the first batch sets the statistics.
pub const OBS_NORM_INITIAL_COUNT: f64 = 1e-4;

/// One parameter tensor inside the flat buffer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParamInfo {
    /// PyTorch-style name, e.g. `actor.layer1.weight`.
    pub name: String,
    /// `[out, in]` for weights, `[out]` for biases (PyTorch's `nn.Linear` convention).
    pub shape: Vec<usize>,
    /// Offset in the flat buffer, in elements.
    pub offset: usize,
    /// Number of elements.
    pub len: usize,
}

impl PolicyArch {
    /// The parameters in their fixed order. This order is the wire order of the weights
    /// broadcast and the order of tensors in a checkpoint:
    ///
    /// separate networks: `actor.layer{1,2,3}.{weight,bias}` then `critic.layer{1,2,3}.{weight,bias}`;
    /// shared backbone: `backbone.layer{1,2}.{weight,bias}`, `actor_head.{weight,bias}`,
    /// `critic_head.{weight,bias}`; a Gaussian policy then has `log_std` `[action_dim]`;
    /// an observation-normalising one ends with `obs_rms.mean` `[obs_dim]`, `obs_rms.var`
    /// `[obs_dim]` and `obs_rms.count` `[1]`.
    pub fn layout(&self) -> Vec<ParamInfo> {
        let (i, h, a) = (self.obs_dim, self.hidden, self.action.head_outputs());
        let mut shapes: Vec<(String, Vec<usize>)> = Vec::new();
        let mut linear = |prefix: &str, out: usize, inp: usize| {
            shapes.push((format!("{prefix}.weight"), vec![out, inp]));
            shapes.push((format!("{prefix}.bias"), vec![out]));
        };
        if self.shared_backbone {
            linear("backbone.layer1", h, i);
            linear("backbone.layer2", h, h);
            linear("actor_head", a, h);
            linear("critic_head", 1, h);
        } else {
            linear("actor.layer1", h, i);
            linear("actor.layer2", h, h);
            linear("actor.layer3", a, h);
            linear("critic.layer1", h, i);
            linear("critic.layer2", h, h);
            linear("critic.layer3", 1, h);
        }
        if let ActionDistribution::DiagGaussian { action_dim } = self.action {
            shapes.push(("log_std".into(), vec![action_dim]));
        }
        if self.normalize_observations {
            shapes.push(("obs_rms.mean".into(), vec![i]));
            shapes.push(("obs_rms.var".into(), vec![i]));
            shapes.push(("obs_rms.count".into(), vec![1]));
        }
        let mut offset = 0;
        shapes
            .into_iter()
            .map(|(name, shape)| {
                let len = shape.iter().product();
                let info = ParamInfo {
                    name,
                    shape,
                    offset,
                    len,
                };
                offset += len;
                info
            })
            .collect()
    }

    /// The position of each layer in [`PolicyArch::layout`], the one place that knows it.
    pub fn layer_indices(&self) -> LayerIndices {
        let (actor, critic) = if self.shared_backbone {
            ([0, 2, 4], [0, 2, 6])
        } else {
            ([0, 2, 4], [6, 8, 10])
        };
        let log_std = (!self.action.is_discrete()).then_some(critic[2] + 2);
        let after = log_std.map_or(critic[2] + 2, |i| i + 1);
        LayerIndices {
            actor,
            critic,
            log_std,
            obs_rms: self.normalize_observations.then_some(after),
        }
    }

    /// Number of trained parameters: every entry of the layout but the observation
    /// statistics, which come last.
    pub fn num_trainable(&self) -> usize {
        let layout = self.layout();
        match self.layer_indices().obs_rms {
            Some(i) => layout[i].offset,
            None => layout.iter().map(|p| p.len).sum(),
        }
    }

    /// Total number of parameters (length of the flat buffer).
    pub fn num_params(&self) -> usize {
        self.layout().iter().map(|p| p.len).sum()
    }

    /// Checks that the options make sense, with a message naming the bad value.
    pub fn validate(&self) -> Result<(), String> {
        if self.obs_dim == 0 {
            return Err("policy needs obs_dim >= 1 (got 0)".into());
        }
        match self.action {
            ActionDistribution::Categorical { num_actions } if num_actions < 2 => {
                return Err(format!(
                    "a categorical policy needs num_actions >= 2 (got {num_actions})"
                ))
            }
            ActionDistribution::DiagGaussian { action_dim: 0 } => {
                return Err("a Gaussian policy needs action_dim >= 1 (got 0)".into())
            }
            _ => {}
        }
        if !self.log_std_init.is_finite() {
            return Err(format!(
                "log_std_init must be finite, got {}",
                self.log_std_init
            ));
        }
        if self.hidden == 0 || self.hidden > 65_536 {
            return Err(format!(
                "hidden_dimensions must be in 1..=65536, got {}",
                self.hidden
            ));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(format!("dropout must be in [0, 1), got {}", self.dropout));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arch(shared: bool) -> PolicyArch {
        PolicyArch {
            obs_dim: 4,
            action: ActionDistribution::Categorical { num_actions: 2 },
            hidden: 64,
            activation: Activation::Relu,
            dropout: 0.2,
            shared_backbone: shared,
            init: InitScheme::TorchDefault,
            log_std_init: 0.0,
            normalize_observations: false,
        }
    }

    #[test]
    fn gaussian_layout_ends_with_the_log_std() {
        let mut a = arch(false);
        a.action = ActionDistribution::DiagGaussian { action_dim: 3 };
        // actor head 64*3+3 instead of 64*2+2: one more output; then log_std [3].
        assert_eq!(a.num_params(), 4610 + 65 + 4545 + 3);
        let l = a.layout();
        let idx = a.layer_indices();
        assert_eq!(idx.log_std, Some(12));
        assert_eq!(l[12].name, "log_std");
        assert_eq!(l[12].shape, vec![3]);
        assert_eq!(l[idx.actor[2]].shape, vec![3, 64]);
        assert_eq!(l[idx.critic[2]].name, "critic.layer3.weight");
        let shared = PolicyArch {
            shared_backbone: true,
            ..a
        };
        let idx = shared.layer_indices();
        assert!(idx.shared());
        assert_eq!(shared.layout()[idx.log_std.unwrap()].name, "log_std");
        assert_eq!(shared.layout()[idx.critic[2]].name, "critic_head.weight");
    }

    #[test]
    fn observation_statistics_come_last_and_are_not_trained() {
        let mut a = arch(false);
        a.action = ActionDistribution::DiagGaussian { action_dim: 3 };
        a.normalize_observations = true;
        let l = a.layout();
        let idx = a.layer_indices();
        assert_eq!(idx.obs_rms, Some(13));
        assert_eq!(
            l[13..].iter().map(|p| p.name.as_str()).collect::<Vec<_>>(),
            ["obs_rms.mean", "obs_rms.var", "obs_rms.count"]
        );
        assert_eq!(a.num_params(), 4610 + 65 + 4545 + 3 + 4 + 4 + 1);
        assert_eq!(a.num_trainable(), a.num_params() - 9);
        a.normalize_observations = false;
        assert_eq!(a.num_trainable(), a.num_params());
    }

    #[test]
    fn distribution_sizes() {
        let c = ActionDistribution::Categorical { num_actions: 3 };
        assert_eq!((c.head_outputs(), c.param_dim(), c.action_dim()), (3, 3, 1));
        let g = ActionDistribution::DiagGaussian { action_dim: 2 };
        assert_eq!((g.head_outputs(), g.param_dim(), g.action_dim()), (2, 4, 2));
        let json = serde_json::to_string(&g).unwrap();
        assert_eq!(json, r#"{"kind":"diag_gaussian","action_dim":2}"#);
    }

    #[test]
    fn separate_layout_counts_by_hand() {
        // actor: 4*64+64 + 64*64+64 + 64*2+2 = 320 + 4160 + 130 = 4610
        // critic: 320 + 4160 + 64*1+1 = 4545
        let a = arch(false);
        assert_eq!(a.num_params(), 4610 + 4545);
        let l = a.layout();
        assert_eq!(l.len(), 12);
        assert_eq!(l[0].name, "actor.layer1.weight");
        assert_eq!(l[0].shape, vec![64, 4]);
        assert_eq!(l[6].name, "critic.layer1.weight");
        assert_eq!(l[6].offset, 4610);
        assert_eq!(l[11].name, "critic.layer3.bias");
        assert_eq!(l[11].offset + l[11].len, 9155);
    }

    #[test]
    fn shared_layout_counts_by_hand() {
        // 320 + 4160 + 130 + 65 = 4675
        let a = arch(true);
        assert_eq!(a.num_params(), 4675);
        let l = a.layout();
        assert_eq!(l[4].name, "actor_head.weight");
        assert_eq!(l[7].name, "critic_head.bias");
    }

    #[test]
    fn validation_names_the_problem() {
        let mut a = arch(false);
        a.dropout = 1.0;
        assert!(a.validate().unwrap_err().contains("dropout"));
        a.dropout = 0.0;
        a.hidden = 0;
        assert!(a.validate().unwrap_err().contains("hidden"));
    }
}
