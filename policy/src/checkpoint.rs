//! The policy on disk: `policy.safetensors` (one f32 tensor per parameter, PyTorch names and
//! shapes) and `policy.json` (the architecture, enough to rebuild the network in PyTorch).
//! Each file is written to a temporary name, synced and renamed, so a crash mid-write never
//! leaves a half-written file under the real name.

use crate::arch::{ParamInfo, PolicyArch};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

pub const POLICY_WEIGHTS_FILE: &str = "policy.safetensors";
pub const POLICY_ARCH_FILE: &str = "policy.json";
/// Written into the JSON so a reader can tell what it is looking at.
pub const POLICY_FORMAT: &str = "proxima-policy-v1";

/// Contents of `policy.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PolicyFile {
    pub format: String,
    pub env_id: String,
    pub arch: PolicyArch,
    /// The tensors of `policy.safetensors` in the flat-buffer order.
    pub parameters: Vec<ParamInfo>,
    /// How the network computes, in words, for someone rebuilding it elsewhere.
    pub forward: String,
}

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not a valid policy file: {reason}")]
    Invalid { path: String, reason: String },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Writes `bytes` to `path` atomically: a temporary file in the same folder, fsync, rename.
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let tmp = path.with_extension(format!("tmp-{}", std::process::id()));
    {
        let mut f = std::fs::File::create(&tmp).map_err(io_err(&tmp))?;
        f.write_all(bytes).map_err(io_err(&tmp))?;
        f.sync_all().map_err(io_err(&tmp))?;
    }
    std::fs::rename(&tmp, path).map_err(io_err(path))
}

fn forward_description(arch: &PolicyArch) -> String {
    let act = match arch.activation {
        crate::Activation::Relu => "relu",
        crate::Activation::Tanh => "tanh",
    };
    let head = if arch.action.is_discrete() {
        "logits"
    } else {
        "mean"
    };
    let mut s = String::new();
    if arch.normalize_observations {
        s += "obs = clip((obs - obs_rms.mean) / sqrt(obs_rms.var + 1e-8), -10, 10) first (running statistics saved with the weights, not trained; obs_rms.count is how many observations they summarise); ";
    }
    if arch.shared_backbone {
        s += &format!("h = {act}(backbone.layer2({act}(backbone.layer1(obs)))); {head} = actor_head(h); value = critic_head(h); ");
    } else {
        s += &format!("{head} = actor.layer3({act}(actor.layer2({act}(actor.layer1(obs))))); value = critic.layer3({act}(critic.layer2({act}(critic.layer1(obs))))); ");
    }
    s += &format!(
        "each layer y = x @ weight.T + bias; dropout {} after each {act} while training only; ",
        arch.dropout
    );
    s += if arch.action.is_discrete() {
        "action ~ Categorical(softmax(logits)); greedy play: argmax(logits)"
    } else {
        "action ~ Normal(mean, exp(log_std)) per component (log_std does not depend on obs), clipped to the action space's bounds before stepping; greedy play: clip(mean, low, high)"
    };
    s
}

/// Writes `policy.safetensors` and `policy.json` into `dir` (which must exist).
/// `flat` is the parameter buffer in [`PolicyArch::layout`] order.
pub fn write_policy(
    dir: &Path,
    env_id: &str,
    arch: &PolicyArch,
    flat: &[f32],
) -> Result<(), CheckpointError> {
    let layout = arch.layout();
    let expected: usize = layout.iter().map(|p| p.len).sum();
    let weights_path = dir.join(POLICY_WEIGHTS_FILE);
    if flat.len() != expected {
        return Err(CheckpointError::Invalid {
            path: weights_path.display().to_string(),
            reason: format!(
                "{} parameters given, architecture has {expected}",
                flat.len()
            ),
        });
    }
    let bytes: Vec<u8> = flat.iter().flat_map(|v| v.to_le_bytes()).collect();
    let views = layout
        .iter()
        .map(|p| {
            let data = &bytes[p.offset * 4..(p.offset + p.len) * 4];
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, p.shape.clone(), data)
                .map(|v| (p.name.clone(), v))
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| CheckpointError::Invalid {
            path: weights_path.display().to_string(),
            reason: e.to_string(),
        })?;
    let meta = Some(HashMap::from([(
        "format".to_string(),
        POLICY_FORMAT.to_string(),
    )]));
    let encoded =
        safetensors::tensor::serialize(views, &meta).map_err(|e| CheckpointError::Invalid {
            path: weights_path.display().to_string(),
            reason: e.to_string(),
        })?;
    atomic_write(&weights_path, &encoded)?;
    let file = PolicyFile {
        format: POLICY_FORMAT.to_string(),
        env_id: env_id.to_string(),
        arch: arch.clone(),
        parameters: layout,
        forward: forward_description(arch),
    };
    let json = serde_json::to_vec_pretty(&file).expect("PolicyFile serialises");
    atomic_write(&dir.join(POLICY_ARCH_FILE), &json)
}

/// Reads a policy written by [`write_policy`]: its description and the flat parameter buffer.
pub fn read_policy(dir: &Path) -> Result<(PolicyFile, Vec<f32>), CheckpointError> {
    let json_path = dir.join(POLICY_ARCH_FILE);
    let text = std::fs::read(&json_path).map_err(io_err(&json_path))?;
    let file: PolicyFile = serde_json::from_slice(&text).map_err(|e| CheckpointError::Invalid {
        path: json_path.display().to_string(),
        reason: e.to_string(),
    })?;
    let weights_path = dir.join(POLICY_WEIGHTS_FILE);
    let invalid = |reason: String| CheckpointError::Invalid {
        path: weights_path.display().to_string(),
        reason,
    };
    let bytes = std::fs::read(&weights_path).map_err(io_err(&weights_path))?;
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| invalid(e.to_string()))?;
    let layout = file.arch.layout();
    let mut flat = vec![0f32; layout.iter().map(|p| p.len).sum()];
    for p in &layout {
        let t = st
            .tensor(&p.name)
            .map_err(|e| invalid(format!("{}: {e}", p.name)))?;
        if t.dtype() != safetensors::Dtype::F32 || t.shape() != p.shape.as_slice() {
            return Err(invalid(format!(
                "{} has dtype {:?} shape {:?}, expected F32 {:?}",
                p.name,
                t.dtype(),
                t.shape(),
                p.shape
            )));
        }
        for (dst, chunk) in flat[p.offset..p.offset + p.len]
            .iter_mut()
            .zip(t.data().chunks_exact(4))
        {
            *dst = f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]);
        }
    }
    if let Some(i) = flat.iter().position(|v| !v.is_finite()) {
        return Err(invalid(format!("parameter {i} is not finite")));
    }
    Ok((file, flat))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Activation, InitScheme};

    #[test]
    fn policy_files_round_trip() {
        let arch = PolicyArch {
            obs_dim: 4,
            action: crate::ActionDistribution::Categorical { num_actions: 2 },
            hidden: 3,
            activation: Activation::Relu,
            dropout: 0.2,
            shared_backbone: false,
            init: InitScheme::TorchDefault,
            log_std_init: 0.0,
            normalize_observations: false,
        };
        let flat: Vec<f32> = (0..arch.num_params())
            .map(|i| i as f32 * 0.5 - 3.0)
            .collect();
        let dir = std::env::temp_dir().join(format!("proxima-policy-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        write_policy(&dir, "CartPole-v1", &arch, &flat).unwrap();
        let (file, back) = read_policy(&dir).unwrap();
        assert_eq!(back, flat);
        assert_eq!(file.arch, arch);
        assert_eq!(file.env_id, "CartPole-v1");
        // No temporary file is left behind.
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 2, "{names:?}");
        // A truncated weights file is refused with a reason, not a panic.
        let wp = dir.join(POLICY_WEIGHTS_FILE);
        let bytes = std::fs::read(&wp).unwrap();
        std::fs::write(&wp, &bytes[..bytes.len() / 2]).unwrap();
        assert!(matches!(
            read_policy(&dir),
            Err(CheckpointError::Invalid { .. })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
