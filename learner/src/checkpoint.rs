//! Checkpoints of a run: `RUN_DIR/checkpoint/` holds the policy (`policy.safetensors`,
//! `policy.json`), the optimizer state (`optimizer.safetensors`) and the counters
//! (`state.json`), everything needed to resume.
//!
//! Atomicity: a checkpoint is written complete into a fresh sibling folder, synced, and
//! then swapped with the old one in one `renameat2(RENAME_EXCHANGE)` call, so at every
//! instant `checkpoint/` is either the whole old checkpoint or the whole new one.

use crate::config::PpoConfig;
use crate::network::Policy;
use crate::optim::FlatAdam;
use proxima_policy::checkpoint::{atomic_write, read_policy, write_policy, CheckpointError};
use proxima_policy::PolicyArch;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use tch::Tensor;

pub use crate::config::files::CHECKPOINT_DIR;
use crate::config::files::{METRICS_FILE, STATE_FILE};
const OPTIMIZER_FILE: &str = "optimizer.safetensors";

/// Counters saved with a checkpoint (`state.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingState {
    pub updates: u64,
    pub env_steps: u64,
    pub episodes: u64,
    pub policy_version: u64,
    pub wall_seconds: f64,
    pub adam_step: u64,
    pub solved: bool,
    pub train_returns: Vec<f64>,
    /// NaN (an evaluation that gave up early) is written as null.
    #[serde(with = "nan_as_null")]
    pub test_returns: Vec<f64>,
    #[serde(with = "nan_as_null")]
    pub policy_losses: Vec<f64>,
    #[serde(with = "nan_as_null")]
    pub value_losses: Vec<f64>,
    /// Rejections by reason, stale rollouts, restarts, skipped gradient steps.
    #[serde(default)]
    pub counters: crate::run_log::RunCounters,
    /// The reward scaling statistics, when the run normalises rewards.
    #[serde(default)]
    pub reward_scaler: Option<crate::reward_scale::RewardScaler>,
    pub config: PpoConfig,
}

/// JSON has no NaN: such values travel as null.
mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        v.iter()
            .map(|x| (!x.is_nan()).then_some(*x))
            .collect::<Vec<Option<f64>>>()
            .serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Ok(Vec::<Option<f64>>::deserialize(d)?
            .into_iter()
            .map(|x| x.unwrap_or(f64::NAN))
            .collect())
    }
}

/// A checkpoint read back.
pub struct Loaded {
    pub state: TrainingState,
    pub arch: PolicyArch,
    pub flat: Vec<f32>,
    pub exp_avg: Vec<f32>,
    pub exp_avg_sq: Vec<f32>,
}

fn host(t: &Tensor) -> Vec<f32> {
    let n = t.numel();
    let mut v = vec![0f32; n];
    t.to_device(tch::Device::Cpu)
        .contiguous()
        .copy_data(&mut v, n);
    v
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Writes `run_dir/checkpoint/` atomically (see the module doc).
pub fn save(
    run_dir: &Path,
    env_id: &str,
    policy: &Policy,
    adam: &FlatAdam,
    state: &TrainingState,
) -> Result<PathBuf, CheckpointError> {
    let final_dir = run_dir.join(CHECKPOINT_DIR);
    let tmp = run_dir.join(format!(".checkpoint.tmp-{}", std::process::id()));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    let flat = policy.to_flat_vec().map_err(|e| CheckpointError::Invalid {
        path: tmp.display().to_string(),
        reason: e.to_string(),
    })?;
    write_policy(&tmp, env_id, policy.arch(), &flat)?;
    let m = host(&adam.exp_avg);
    let v = host(&adam.exp_avg_sq);
    let to_bytes = |x: &[f32]| x.iter().flat_map(|f| f.to_le_bytes()).collect::<Vec<u8>>();
    let (mb, vb) = (to_bytes(&m), to_bytes(&v));
    let opt_path = tmp.join(OPTIMIZER_FILE);
    let invalid = |e: safetensors::SafeTensorError| CheckpointError::Invalid {
        path: opt_path.display().to_string(),
        reason: e.to_string(),
    };
    let views = vec![
        (
            "exp_avg",
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![m.len()], &mb)
                .map_err(invalid)?,
        ),
        (
            "exp_avg_sq",
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![v.len()], &vb)
                .map_err(invalid)?,
        ),
    ];
    let meta = Some(HashMap::from([(
        "adam_step".to_string(),
        adam.step.to_string(),
    )]));
    let bytes = safetensors::tensor::serialize(views, &meta).map_err(invalid)?;
    atomic_write(&opt_path, &bytes)?;
    let json = serde_json::to_vec_pretty(state).expect("TrainingState serialises");
    atomic_write(&tmp.join(STATE_FILE), &json)?;
    swap_into_place(&tmp, &final_dir)?;
    Ok(final_dir)
}

/// Moves `tmp` to `dst` atomically, exchanging with an existing `dst` and removing the old one.
fn swap_into_place(tmp: &Path, dst: &Path) -> Result<(), CheckpointError> {
    if !dst.exists() {
        return std::fs::rename(tmp, dst).map_err(io(dst));
    }
    use std::os::unix::ffi::OsStrExt;
    let c = |p: &Path| std::ffi::CString::new(p.as_os_str().as_bytes()).expect("path without NUL");
    let (a, b) = (c(tmp), c(dst));
    // SAFETY: both are valid NUL-terminated paths; renameat2 only reads them.
    let rc = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            a.as_ptr(),
            libc::AT_FDCWD,
            b.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if rc != 0 {
        return Err(io(dst)(std::io::Error::last_os_error()));
    }
    // `tmp` now holds the previous checkpoint.
    std::fs::remove_dir_all(tmp).map_err(io(tmp))
}

/// Reads `run_dir/checkpoint/`.
pub fn load(run_dir: &Path) -> Result<Loaded, CheckpointError> {
    let dir = run_dir.join(CHECKPOINT_DIR);
    let (file, flat) = read_policy(&dir)?;
    let state_path = dir.join(STATE_FILE);
    let text = std::fs::read(&state_path).map_err(io(&state_path))?;
    let state: TrainingState =
        serde_json::from_slice(&text).map_err(|e| CheckpointError::Invalid {
            path: state_path.display().to_string(),
            reason: e.to_string(),
        })?;
    let opt_path = dir.join(OPTIMIZER_FILE);
    let bytes = std::fs::read(&opt_path).map_err(io(&opt_path))?;
    let invalid = |reason: String| CheckpointError::Invalid {
        path: opt_path.display().to_string(),
        reason,
    };
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| invalid(e.to_string()))?;
    let read = |name: &str| -> Result<Vec<f32>, CheckpointError> {
        let t = st
            .tensor(name)
            .map_err(|e| invalid(format!("{name}: {e}")))?;
        if t.dtype() != safetensors::Dtype::F32 || t.shape() != [flat.len()] {
            return Err(invalid(format!("{name}: expected F32 [{}]", flat.len())));
        }
        Ok(t.data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    };
    let (exp_avg, exp_avg_sq) = (read("exp_avg")?, read("exp_avg_sq")?);
    Ok(Loaded {
        state,
        arch: file.arch,
        flat,
        exp_avg,
        exp_avg_sq,
    })
}

/// Restores the optimizer moments and step count from a loaded checkpoint.
pub fn restore_adam(adam: &mut FlatAdam, loaded: &Loaded) {
    let _g = tch::no_grad_guard();
    let dev = adam.exp_avg.device();
    adam.exp_avg
        .copy_(&Tensor::from_slice(&loaded.exp_avg).to_device(dev));
    adam.exp_avg_sq
        .copy_(&Tensor::from_slice(&loaded.exp_avg_sq).to_device(dev));
    adam.step = loaded.state.adam_step;
}

/// Prepares `run_dir` to continue from its last checkpoint: reads it, and cuts
/// `metrics.csv` back to the rows the checkpoint covers (rows written after it belong to
/// updates whose results were lost with the crash), so the curves continue where the
/// counters do. Removes a stale `summary.json`.
pub fn prepare_resume(run_dir: &Path) -> Result<Loaded, CheckpointError> {
    let loaded = load(run_dir)?;
    let csv = run_dir.join(METRICS_FILE);
    if let Ok(text) = std::fs::read_to_string(&csv) {
        let mut kept: Vec<&str> = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let update: Option<u64> = line.split(',').next().and_then(|f| f.parse().ok());
            if i == 0 || update.is_some_and(|u| u <= loaded.state.updates) {
                kept.push(line);
            }
        }
        let mut out = kept.join("\n");
        out.push('\n');
        atomic_write(&csv, out.as_bytes())?;
    }
    let _ = std::fs::remove_file(run_dir.join(crate::summary::SUMMARY_FILE));
    Ok(loaded)
}

/// Puts a loaded checkpoint into the policy and optimizer.
pub fn restore_updater(
    updater: &mut crate::update::PpoUpdater,
    loaded: &Loaded,
) -> Result<(), CheckpointError> {
    if loaded.arch != *updater.policy.arch() {
        return Err(CheckpointError::Invalid {
            path: CHECKPOINT_DIR.into(),
            reason: format!(
                "the checkpoint's network {:?} differs from the configured one {:?}",
                loaded.arch,
                updater.policy.arch()
            ),
        });
    }
    updater
        .policy
        .load_flat(&loaded.flat)
        .map_err(|e| CheckpointError::Invalid {
            path: CHECKPOINT_DIR.into(),
            reason: e.to_string(),
        })?;
    restore_adam(&mut updater.adam, loaded);
    if updater.reward_scaler.is_some() {
        updater.reward_scaler = Some(loaded.state.reward_scaler.clone().unwrap_or_default());
    }
    Ok(())
}
