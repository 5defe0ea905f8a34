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

/// Everything needed to build the network; travels in the run spec as JSON and is saved
/// beside every checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyArch {
    /// Length of one observation.
    pub obs_dim: usize,
    /// Number of discrete actions (logits per observation).
    pub num_actions: usize,
    /// Width of both hidden layers.
    pub hidden: usize,
    pub activation: Activation,
    /// Dropout probability after each hidden activation while training (0 = none).
    pub dropout: f64,
    /// One backbone with a policy head and a value head, instead of two separate networks.
    pub shared_backbone: bool,
    pub init: InitScheme,
}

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
    /// `critic_head.{weight,bias}`.
    pub fn layout(&self) -> Vec<ParamInfo> {
        let (i, h, a) = (self.obs_dim, self.hidden, self.num_actions);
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

    /// Total number of parameters (length of the flat buffer).
    pub fn num_params(&self) -> usize {
        self.layout().iter().map(|p| p.len).sum()
    }

    /// Checks that the options make sense, with a message naming the bad value.
    pub fn validate(&self) -> Result<(), String> {
        if self.obs_dim == 0 || self.num_actions < 2 {
            return Err(format!(
                "policy needs obs_dim >= 1 and num_actions >= 2 (got {} and {})",
                self.obs_dim, self.num_actions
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
            num_actions: 2,
            hidden: 64,
            activation: Activation::Relu,
            dropout: 0.2,
            shared_backbone: shared,
            init: InitScheme::TorchDefault,
        }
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
