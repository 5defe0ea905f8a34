//! The actor-critic network of [`proxima_policy::PolicyArch`] on libtorch, for training,
//! with every parameter inside one flat buffer.
//!
//! Why one flat buffer: the weights broadcast is that buffer as it is (one copy to the host),
//! and the optimizer, gradient clipping and checkpointing each become a handful of libtorch
//! calls on one tensor instead of one call per parameter tensor. Each parameter is a leaf
//! tensor that shares storage with the flat buffer, so an in-place update of the flat buffer
//! is an update of the network.

use proxima_policy::{
    ActingPolicy, Activation, InitScheme, ParamInfo, PolicyArch, PolicyError, OBS_NORM_CLIP,
    OBS_NORM_EPSILON,
};
use tch::{Device, Kind, Tensor};

/// What can go wrong with the libtorch network: the policy's own errors, or libtorch's.
#[derive(Debug, thiserror::Error)]
pub enum NetworkError {
    #[error(transparent)]
    Policy(#[from] PolicyError),
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
}

/// The network: separate actor and critic (the tutorial's), or a shared backbone with a
/// policy head and a value head. Each trunk is three linear layers with the activation and
/// dropout after the first two.
pub struct Policy {
    arch: PolicyArch,
    layout: Vec<ParamInfo>,
    device: Device,
    /// `[num_params]` f32, not tracked by autograd: the parameters, in [`PolicyArch::layout`] order.
    flat: Tensor,
    /// Leaves requiring grad, each sharing storage with `flat`, in layout order.
    params: Vec<Tensor>,
}

impl Policy {
    /// Builds a freshly initialised network. Initialisation draws from libtorch's global
    /// generator, so `tch::manual_seed` before this call makes it repeatable.
    pub fn new(arch: &PolicyArch, device: Device) -> Result<Self, NetworkError> {
        arch.validate()
            .map_err(|e| NetworkError::from(PolicyError::BadArch(e)))?;
        let layout = arch.layout();
        let num_params: usize = layout.iter().map(|p| p.len).sum();
        let flat = Tensor::f_zeros([num_params as i64], (Kind::Float, device))?;
        let mut params = Vec::with_capacity(layout.len());
        tch::no_grad(|| -> Result<(), NetworkError> {
            for (index, info) in layout.iter().enumerate() {
                let shape: Vec<i64> = info.shape.iter().map(|&d| d as i64).collect();
                let mut view = flat
                    .f_narrow(0, info.offset as i64, info.len as i64)?
                    .f_view(shape.as_slice())?;
                init_param(arch, &layout, index, &mut view)?;
                // The observation statistics are part of the state, not trained.
                let trained = arch.layer_indices().obs_rms.is_none_or(|i| index < i);
                params.push(view.f_detach()?.f_set_requires_grad(trained)?);
            }
            Ok(())
        })?;
        Ok(Self {
            arch: arch.clone(),
            layout,
            device,
            flat,
            params,
        })
    }

    pub fn arch(&self) -> &PolicyArch {
        &self.arch
    }

    /// The parameters in their fixed order (see [`PolicyArch::layout`]).
    pub fn layout(&self) -> &[ParamInfo] {
        &self.layout
    }

    pub fn num_params(&self) -> usize {
        self.flat.numel()
    }

    pub fn device(&self) -> Device {
        self.device
    }

    /// `[num_params]`: the flat parameter buffer (not tracked by autograd). In-place changes
    /// to it change the network.
    pub fn flat(&self) -> &Tensor {
        &self.flat
    }

    /// The autograd leaves, in layout order: every trained parameter (the observation
    /// statistics, which come last, are not among them); gradients of a loss are taken with
    /// respect to these.
    pub fn parameters(&self) -> &[Tensor] {
        match self.arch.layer_indices().obs_rms {
            Some(i) => &self.params[..i],
            None => &self.params,
        }
    }

    /// The observation as the first layer sees it: normalised by the running statistics
    /// (`clip((obs - mean) / sqrt(var + 1e-8), -10, 10)`) when the policy has them.
    pub fn normalized_obs(&self, obs: &Tensor) -> Tensor {
        match self.arch.layer_indices().obs_rms {
            None => obs.shallow_clone(),
            Some(i) => {
                let (mean, var) = (&self.params[i], &self.params[i + 1]);
                ((obs - mean) / (var + OBS_NORM_EPSILON).sqrt())
                    .clamp(-OBS_NORM_CLIP, OBS_NORM_CLIP)
            }
        }
    }

    /// Folds the observations `obs` (`[N, obs_dim]`, raw) into the running statistics, as
    /// Stable-Baselines3's `RunningMeanStd` does (the parallel update of mean, variance and
    /// count in f64); nothing when the policy does not normalise observations.
    pub fn update_obs_statistics(&self, obs: &Tensor) -> Result<(), NetworkError> {
        let Some(i) = self.arch.layer_indices().obs_rms else {
            return Ok(());
        };
        let _guard = tch::no_grad_guard();
        let d = self.arch.obs_dim;
        let n = obs.size()[0] as f64;
        let host = |t: &Tensor| -> Result<Vec<f64>, NetworkError> {
            let mut v = vec![0f32; t.numel()];
            t.f_to_device(Device::Cpu)?.f_copy_data(&mut v, t.numel())?;
            Ok(v.into_iter().map(f64::from).collect())
        };
        let x = obs.f_to_kind(Kind::Double)?;
        let batch_mean = host(
            &x.f_mean_dim(0, false, Kind::Double)?
                .f_to_kind(Kind::Float)?,
        )?;
        let batch_var = host(&x.f_var_dim(0, false, false)?.f_to_kind(Kind::Float)?)?;
        let (mean, var, count) = (
            host(&self.params[i])?,
            host(&self.params[i + 1])?,
            host(&self.params[i + 2])?[0],
        );
        let total = count + n;
        let mut new_mean = vec![0f32; d];
        let mut new_var = vec![0f32; d];
        for k in 0..d {
            let delta = batch_mean[k] - mean[k];
            new_mean[k] = (mean[k] + delta * n / total) as f32;
            let m2 = var[k] * count + batch_var[k] * n + delta * delta * count * n / total;
            new_var[k] = (m2 / total) as f32;
        }
        let write = |t: &Tensor, v: &[f32]| -> Result<(), NetworkError> {
            let src = Tensor::f_from_slice(v)?.f_to_device(self.device)?;
            t.shallow_clone().f_copy_(&src)?;
            Ok(())
        };
        write(&self.params[i], &new_mean)?;
        write(&self.params[i + 1], &new_var)?;
        write(&self.params[i + 2], &[total as f32])?;
        Ok(())
    }

    /// Forward pass. `obs`: `[N, obs_dim]` f32 on the policy's device. Returns the action
    /// distribution's parameters `[N, param_dim]` (the logits, or the mean then the log-std
    /// repeated on every row) and the state values `[N]`. `train` turns dropout on.
    pub fn forward(&self, obs: &Tensor, train: bool) -> (Tensor, Tensor) {
        let (head, values) = self.forward_head(&self.normalized_obs(obs), train);
        let params = match self.arch.layer_indices().log_std {
            None => head,
            Some(i) => {
                let log_std = self.params[i].unsqueeze(0).expand_as(&head);
                Tensor::cat(&[head, log_std], 1)
            }
        };
        (params, values)
    }

    /// The actor head's outputs `[N, head_outputs]` (logits, or the Gaussian's mean) and the
    /// values `[N]`, from already normalised observations.
    pub fn forward_head(&self, obs: &Tensor, train: bool) -> (Tensor, Tensor) {
        let p = &self.params;
        let idx = self.arch.layer_indices();
        let act = self.arch.activation;
        let drop = self.arch.dropout;
        let hidden = |x: &Tensor, w: &Tensor, b: &Tensor| -> Tensor {
            let y = x.linear(w, Some(b));
            let y = match act {
                Activation::Relu => y.relu(),
                Activation::Tanh => y.tanh(),
            };
            if drop > 0.0 && train {
                y.dropout(drop, true)
            } else {
                y
            }
        };
        let trunk =
            |[l1, l2, _]: [usize; 3]| hidden(&hidden(obs, &p[l1], &p[l1 + 1]), &p[l2], &p[l2 + 1]);
        let head = |h: &Tensor, w: usize| h.linear(&p[w], Some(&p[w + 1]));
        let ha = trunk(idx.actor);
        let logits = head(&ha, idx.actor[2]);
        let hc = if idx.shared() { ha } else { trunk(idx.critic) };
        let values = head(&hc, idx.critic[2]).squeeze_dim(-1);
        (logits, values)
    }

    /// Inference for acting, on host data: `obs` is `[n * obs_dim]` row-major; writes
    /// `params_out` `[n * param_dim]` (see [`Policy::forward`]) and `values_out` `[n]`. No
    /// autograd graph is built.
    pub fn infer_host(
        &self,
        obs: &[f32],
        n: usize,
        train: bool,
        params_out: &mut [f32],
        values_out: &mut [f32],
    ) -> Result<(), NetworkError> {
        let (d, a) = (self.arch.obs_dim, self.arch.action.param_dim());
        debug_assert_eq!(obs.len(), n * d);
        let _guard = tch::no_grad_guard();
        let x = Tensor::f_from_slice(&obs[..n * d])?
            .f_view([n as i64, d as i64])?
            .f_to_device(self.device)?;
        let (params, values) = self.forward(&x, train);
        params
            .f_to_device(Device::Cpu)?
            .f_copy_data(&mut params_out[..n * a], n * a)?;
        values
            .f_to_device(Device::Cpu)?
            .f_copy_data(&mut values_out[..n], n)?;
        Ok(())
    }

    /// Copies the parameters, in layout order, into `dst` (`[num_params]`).
    pub fn pack_into(&self, dst: &mut [f32]) -> Result<(), NetworkError> {
        let n = self.num_params();
        if dst.len() != n {
            return Err(PolicyError::WrongParamCount {
                expected: n,
                got: dst.len(),
            }
            .into());
        }
        self.flat.f_to_device(Device::Cpu)?.f_copy_data(dst, n)?;
        Ok(())
    }

    /// The parameters as a new host vector, in layout order.
    pub fn to_flat_vec(&self) -> Result<Vec<f32>, NetworkError> {
        let mut v = vec![0.0; self.num_params()];
        self.pack_into(&mut v)?;
        Ok(v)
    }

    /// Replaces every parameter from `src` (`[num_params]`, layout order). Rejects a wrong
    /// length or a non-finite value, leaving the network unchanged.
    pub fn load_flat(&mut self, src: &[f32]) -> Result<(), NetworkError> {
        let n = self.num_params();
        if src.len() != n {
            return Err(PolicyError::WrongParamCount {
                expected: n,
                got: src.len(),
            }
            .into());
        }
        if let Some(index) = src.iter().position(|v| !v.is_finite()) {
            return Err(PolicyError::NonFinite { index }.into());
        }
        let t = Tensor::f_from_slice(src)?.f_to_device(self.device)?;
        tch::no_grad(|| self.flat.f_copy_(&t))?;
        Ok(())
    }
}

/// Initialises parameter `index` of `layout` in place (called under `no_grad`).
fn init_param(
    arch: &PolicyArch,
    layout: &[ParamInfo],
    index: usize,
    view: &mut Tensor,
) -> Result<(), NetworkError> {
    let info = &layout[index];
    if let Some(stats) = arch.layer_indices().obs_rms.filter(|&i| index >= i) {
        // Mean 0, variance 1, and a tiny prior count that the first batch outweighs.
        let value = match index - stats {
            0 => 0.0,
            1 => 1.0,
            _ => proxima_policy::OBS_NORM_INITIAL_COUNT,
        };
        let _ = view.f_fill_(value)?;
        return Ok(());
    }
    if arch.layer_indices().log_std == Some(index) {
        // Every component starts at the configured log-std (CleanRL: 0, a unit standard
        // deviation), whatever the weight scheme.
        let _ = view.f_fill_(arch.log_std_init)?;
        return Ok(());
    }
    let is_weight = info.name.ends_with(".weight");
    match arch.init {
        InitScheme::TorchDefault => {
            // nn.Linear.reset_parameters: kaiming_uniform(a = sqrt(5)) on the weight gives
            // bound 1/sqrt(fan_in); the bias uses the same bound.
            let fan_in = if is_weight {
                info.shape[1]
            } else {
                layout[index - 1].shape[1]
            };
            let bound = 1.0 / (fan_in as f64).sqrt();
            let _ = view.f_uniform_(-bound, bound)?;
        }
        InitScheme::Orthogonal => {
            if is_weight {
                let gain = if info.name.starts_with("actor.layer3")
                    || info.name.starts_with("actor_head")
                {
                    0.01
                } else if info.name.starts_with("critic.layer3")
                    || info.name.starts_with("critic_head")
                {
                    1.0
                } else {
                    std::f64::consts::SQRT_2
                };
                let shape: Vec<i64> = info.shape.iter().map(|&d| d as i64).collect();
                let q = tch::nn::f_init(
                    tch::nn::Init::Orthogonal { gain },
                    &shape,
                    Device::Cpu,
                    Kind::Float,
                )?
                .f_to_device(view.device())?;
                view.f_copy_(&q)?;
            } else {
                let _ = view.f_zero_()?;
            }
        }
    }
    Ok(())
}

/// The libtorch device of a configured [`DeviceSpec`](crate::config::DeviceSpec).
/// Checks that `spec` can be used here: for a CUDA device, that this libtorch was built
/// with CUDA and that the GPU is visible. The error is one line saying which and what to do.
pub fn usable_device(spec: crate::config::DeviceSpec) -> Result<Device, String> {
    let crate::config::DeviceSpec::Cuda(i) = spec else {
        return Ok(Device::Cpu);
    };
    if !tch::utils::has_cuda() {
        return Err(format!(
            "device cuda:{i} cannot be used: this libtorch is the CPU-only build (what ./run installs by default); \
             install the CUDA build with `PROXIMA_TORCH=cuda ./run setup`, or use --device cpu"
        ));
    }
    let count = tch::Cuda::device_count();
    if (i as i64) >= count {
        return Err(format!(
            "device cuda:{i} cannot be used: {count} CUDA GPU(s) visible (check nvidia-smi and CUDA_VISIBLE_DEVICES), or use --device cpu"
        ));
    }
    Ok(Device::Cuda(i))
}

pub fn torch_device(spec: crate::config::DeviceSpec) -> Device {
    match spec {
        crate::config::DeviceSpec::Cpu => Device::Cpu,
        crate::config::DeviceSpec::Cuda(i) => Device::Cuda(i),
    }
}

impl ActingPolicy for &Policy {
    fn arch(&self) -> &PolicyArch {
        Policy::arch(self)
    }
    fn act(
        &mut self,
        obs: &[f32],
        n: usize,
        train: bool,
        logits_out: &mut [f32],
        values_out: &mut [f32],
    ) -> Result<(), PolicyError> {
        self.infer_host(obs, n, train, logits_out, values_out)
            .map_err(|e| PolicyError::Backend(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arch(shared: bool, init: InitScheme) -> PolicyArch {
        PolicyArch {
            obs_dim: 4,
            action: proxima_policy::ActionDistribution::Categorical { num_actions: 2 },
            hidden: 8,
            activation: Activation::Tanh,
            dropout: 0.0,
            shared_backbone: shared,
            init,
            log_std_init: 0.0,
            normalize_observations: false,
        }
    }

    #[test]
    fn pack_unpack_round_trip_is_exact() {
        let _rng = crate::test_rng::exclusive();
        tch::manual_seed(1);
        let a = Policy::new(&arch(false, InitScheme::TorchDefault), Device::Cpu).unwrap();
        let v = a.to_flat_vec().unwrap();
        assert_eq!(v.len(), a.arch().num_params());
        let mut b = Policy::new(&arch(false, InitScheme::Orthogonal), Device::Cpu).unwrap();
        assert_ne!(b.to_flat_vec().unwrap(), v);
        b.load_flat(&v).unwrap();
        assert_eq!(b.to_flat_vec().unwrap(), v);
        // The same weights give the same outputs.
        let obs = Tensor::from_slice(&[0.1f32, -0.2, 0.03, 0.4, 1.0, 2.0, -1.0, 0.5]).view([2, 4]);
        let (la, va) = a.forward(&obs, false);
        let (lb, vb) = b.forward(&obs, false);
        assert!(la.equal(&lb) && va.equal(&vb));
    }

    #[test]
    fn flat_buffer_is_in_documented_order() {
        let _rng = crate::test_rng::exclusive();
        tch::manual_seed(2);
        let p = Policy::new(&arch(true, InitScheme::TorchDefault), Device::Cpu).unwrap();
        let flat = p.to_flat_vec().unwrap();
        for (info, param) in p.layout().iter().zip(p.parameters()) {
            let mut v = vec![0f32; info.len];
            param
                .detach()
                .contiguous()
                .view([-1])
                .copy_data(&mut v, info.len);
            assert_eq!(
                &flat[info.offset..info.offset + info.len],
                v.as_slice(),
                "{}",
                info.name
            );
        }
    }

    #[test]
    fn load_rejects_wrong_length_and_nan() {
        let _rng = crate::test_rng::exclusive();
        let mut p = Policy::new(&arch(false, InitScheme::TorchDefault), Device::Cpu).unwrap();
        let n = p.num_params();
        assert!(matches!(
            p.load_flat(&vec![0.0; n - 1]),
            Err(NetworkError::Policy(PolicyError::WrongParamCount { .. }))
        ));
        let mut bad = vec![0.0; n];
        bad[7] = f32::NAN;
        assert!(matches!(
            p.load_flat(&bad),
            Err(NetworkError::Policy(PolicyError::NonFinite { index: 7 }))
        ));
    }

    #[test]
    fn torch_default_init_is_within_bounds() {
        let _rng = crate::test_rng::exclusive();
        tch::manual_seed(3);
        let p = Policy::new(&arch(false, InitScheme::TorchDefault), Device::Cpu).unwrap();
        let flat = p.to_flat_vec().unwrap();
        for info in p.layout() {
            let fan_in = if info.shape.len() == 2 {
                info.shape[1]
            } else {
                0
            };
            if fan_in > 0 {
                let bound = 1.0 / (fan_in as f32).sqrt();
                assert!(flat[info.offset..info.offset + info.len]
                    .iter()
                    .all(|v| v.abs() <= bound));
            }
        }
    }

    #[test]
    fn orthogonal_init_rows_are_orthonormal_times_gain() {
        let _rng = crate::test_rng::exclusive();
        tch::manual_seed(4);
        let p = Policy::new(&arch(false, InitScheme::Orthogonal), Device::Cpu).unwrap();
        // actor.layer2.weight is 8x8 with gain sqrt(2): W W^T = 2 I.
        let w = &p.parameters()[2];
        let wwt = w.matmul(&w.tr()).detach();
        let expected = Tensor::eye(8, (Kind::Float, Device::Cpu)) * 2.0;
        assert!(wwt.allclose(&expected, 1e-5, 1e-5, false));
        // Biases are zero.
        assert_eq!(
            p.parameters()[3].abs().sum(Kind::Float).double_value(&[]),
            0.0
        );
    }

    #[test]
    fn in_place_update_of_flat_changes_the_network() {
        let _rng = crate::test_rng::exclusive();
        let p = Policy::new(&arch(false, InitScheme::TorchDefault), Device::Cpu).unwrap();
        let obs = Tensor::zeros([1, 4], (Kind::Float, Device::Cpu));
        tch::no_grad(|| {
            let _ = p.flat().shallow_clone().fill_(0.0);
        });
        let (logits, values) = p.forward(&obs, false);
        assert_eq!(logits.abs().sum(Kind::Float).double_value(&[]), 0.0);
        assert_eq!(values.abs().sum(Kind::Float).double_value(&[]), 0.0);
    }
    /// The host evaluator and libtorch's network give the same outputs from the same flat
    /// parameters, for both architectures, both activations, both action distributions,
    /// with and without observation normalisation, at hidden widths with a kernel of their
    /// own (16, 32, 64) and without one (24 takes the general loop).
    #[test]
    fn matches_the_libtorch_network() {
        let _rng = crate::test_rng::exclusive();
        use proxima_policy::ActionDistribution::{Categorical, DiagGaussian};
        for hidden in [16, 24, 32, 64] {
            for (shared, act, action, normalize) in [
                (
                    false,
                    Activation::Tanh,
                    Categorical { num_actions: 3 },
                    false,
                ),
                (
                    true,
                    Activation::Relu,
                    Categorical { num_actions: 3 },
                    false,
                ),
                (
                    false,
                    Activation::Relu,
                    Categorical { num_actions: 3 },
                    true,
                ),
                (
                    true,
                    Activation::Tanh,
                    Categorical { num_actions: 3 },
                    false,
                ),
                (
                    false,
                    Activation::Tanh,
                    DiagGaussian { action_dim: 2 },
                    false,
                ),
                (true, Activation::Tanh, DiagGaussian { action_dim: 2 }, true),
            ] {
                let arch = PolicyArch {
                    obs_dim: 4,
                    action,
                    hidden,
                    activation: act,
                    dropout: 0.0,
                    shared_backbone: shared,
                    init: InitScheme::TorchDefault,
                    log_std_init: -0.5,
                    normalize_observations: normalize,
                };
                tch::manual_seed(5);
                let torch = Policy::new(&arch, Device::Cpu).unwrap();
                let n = 7;
                let obs: Vec<f32> = (0..n * 4)
                    .map(|i| ((i * 37 % 23) as f32 - 11.0) * 0.21)
                    .collect();
                // Statistics that are not the initial ones.
                torch
                    .update_obs_statistics(
                        &(Tensor::from_slice(&obs).view([n as i64, 4]) * 3.0 + 1.0),
                    )
                    .unwrap();
                let mut host = proxima_policy::HostPolicy::new(&arch).unwrap();
                host.load_flat(&torch.to_flat_vec().unwrap()).unwrap();
                let p = action.param_dim();
                let (mut lt, mut vt) = (vec![0f32; n * p], vec![0f32; n]);
                let (mut lh, mut vh) = (vec![0f32; n * p], vec![0f32; n]);
                torch.infer_host(&obs, n, false, &mut lt, &mut vt).unwrap();
                host.infer(&obs, n, false, &mut lh, &mut vh);
                for (a, b) in lt.iter().chain(&vt).zip(lh.iter().chain(&vh)) {
                    assert!(
                        (a - b).abs() < 1e-5 * (1.0 + a.abs()),
                        "{hidden} {shared} {act:?} {action:?} {normalize}: {a} vs {b}"
                    );
                }
                if let DiagGaussian { action_dim } = action {
                    // Every row ends with the log-std parameter, at its initial value.
                    assert!(lt
                        .chunks(p)
                        .all(|r| r[action_dim..].iter().all(|&l| l == -0.5)));
                }
            }
        }
    }

    /// The running statistics by hand: prior (0, 1, 1e-4) then the batch [1, 3] of one
    /// feature gives mean 2 and variance 1 (up to the prior's tiny weight), count 2.0001.
    #[test]
    fn observation_statistics_by_hand() {
        let _rng = crate::test_rng::exclusive();
        let arch = PolicyArch {
            obs_dim: 1,
            action: proxima_policy::ActionDistribution::Categorical { num_actions: 2 },
            hidden: 4,
            activation: Activation::Tanh,
            dropout: 0.0,
            shared_backbone: false,
            init: InitScheme::TorchDefault,
            log_std_init: 0.0,
            normalize_observations: true,
        };
        let p = Policy::new(&arch, Device::Cpu).unwrap();
        p.update_obs_statistics(&Tensor::from_slice(&[1.0f32, 3.0]).view([2, 1]))
            .unwrap();
        let flat = p.to_flat_vec().unwrap();
        let n = flat.len();
        let (mean, var, count) = (flat[n - 3], flat[n - 2], flat[n - 1]);
        assert!(
            (mean - 2.0).abs() < 1e-3 && (var - 1.0).abs() < 1e-3,
            "{mean} {var}"
        );
        assert!((count - 2.0001).abs() < 1e-6, "{count}");
        // Normalised as (x - 2) / 1: 5 becomes 3; 100 is clipped to 10.
        let x = p.normalized_obs(&Tensor::from_slice(&[5.0f32, 100.0]).view([2, 1]));
        assert!((x.double_value(&[0, 0]) - 3.0).abs() < 1e-3);
        assert_eq!(x.double_value(&[1, 0]), 10.0);
        assert_eq!(p.parameters().len(), arch.layout().len() - 3);
    }
}
