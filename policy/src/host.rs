//! [`HostPolicy`]: the network evaluated in plain Rust on the host, for acting.
//!
//! Why a second evaluator: an actor needs only the forward pass, on a few to a few hundred
//! observations at a time. Without libtorch an actor process starts in milliseconds
//! instead of the ~0.2 s libtorch's initialisation costs, and a small batch avoids
//! libtorch's per-call overhead. It reads the same [`PolicyArch`] and the same flat
//! parameter buffer (the weights broadcast) in the same order, and a test checks that its
//! outputs equal libtorch's to float precision.

use crate::arch::{Activation, PolicyArch};
use crate::error::PolicyError;

/// One linear layer. Wide layers store their weights transposed (`[in][out]`) so the inner
/// loop runs over contiguous outputs and vectorises; heads (at most [`FEW`] outputs) keep
/// PyTorch's `[out][in]` and run as one dot product per output.
#[derive(Clone, Debug)]
struct Dense {
    inputs: usize,
    outputs: usize,
    /// `[inputs * outputs]`: element `(i, o)` at `i * outputs + o`, or for a head at
    /// `o * inputs + i`.
    weight: Vec<f32>,
    bias: Vec<f32>,
}

impl Dense {
    fn new(inputs: usize, outputs: usize) -> Self {
        Self {
            inputs,
            outputs,
            weight: vec![0.0; inputs * outputs],
            bias: vec![0.0; outputs],
        }
    }

    fn is_head(&self) -> bool {
        self.outputs <= FEW
    }

    /// Loads PyTorch's `[out][in]` weight and `[out]` bias.
    fn load(&mut self, weight: &[f32], bias: &[f32]) {
        if self.is_head() {
            self.weight.copy_from_slice(weight);
        } else {
            for o in 0..self.outputs {
                for i in 0..self.inputs {
                    self.weight[i * self.outputs + o] = weight[o * self.inputs + i];
                }
            }
        }
        self.bias.copy_from_slice(bias);
    }

    /// `y = W x + b` for one row.
    #[inline(always)]
    fn forward(&self, x: &[f32], y: &mut [f32]) {
        // The presets' hidden widths: a fixed-size accumulator.
        match self.outputs {
            16 => return self.forward_fixed::<16>(x, y),
            32 => return self.forward_fixed::<32>(x, y),
            64 => return self.forward_fixed::<64>(x, y),
            128 => return self.forward_fixed::<128>(x, y),
            _ => {}
        }
        if self.is_head() {
            // One dot product per output over contiguous inputs, in 8 lanes. The
            // column-wise loop below would add into memory, one dependent scalar at a time.
            for (o, yo) in y.iter_mut().enumerate() {
                let w = &self.weight[o * self.inputs..(o + 1) * self.inputs];
                *yo = self.bias[o] + dot(w, x);
            }
            return;
        }
        y.copy_from_slice(&self.bias);
        for (i, &xi) in x.iter().enumerate() {
            let w = &self.weight[i * self.outputs..(i + 1) * self.outputs];
            for (yo, &wo) in y.iter_mut().zip(w) {
                *yo += wo * xi;
            }
        }
    }

    /// [`Dense::forward`] for a layer of exactly `N` outputs: an accumulator of fixed size
    /// the compiler keeps in vector registers instead of reloading `y` for every input
    /// (the loop over a slice of runtime length adds into memory: a 1000-episode
    /// evaluation of Pendulum's 32-wide policy took about twice the CPU time that way).
    #[inline(always)]
    fn forward_fixed<const N: usize>(&self, x: &[f32], y: &mut [f32]) {
        let mut acc = [0f32; N];
        acc.copy_from_slice(&self.bias);
        for (i, &xi) in x.iter().enumerate() {
            let w = &self.weight[i * N..(i + 1) * N];
            for (a, &wo) in acc.iter_mut().zip(w) {
                *a += wo * xi;
            }
        }
        y.copy_from_slice(&acc);
    }
}

/// Outputs up to which a layer runs as dot products (the action and value heads).
const FEW: usize = 8;

/// `sum_i w_i x_i` over 8 partial sums (so that it vectorises), then the rest.
#[inline(always)]
fn dot(w: &[f32], x: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let (wc, xc) = (w.chunks_exact(8), x.chunks_exact(8));
    let (wr, xr) = (wc.remainder(), xc.remainder());
    for (wl, xl) in wc.zip(xc) {
        for l in 0..8 {
            acc[l] += wl[l] * xl[l];
        }
    }
    let mut sum = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for (a, b) in wr.iter().zip(xr) {
        sum += a * b;
    }
    sum
}

/// `tanh` as a rational function, accurate to a few float ulps on the whole line and
/// vectorisable (libm's `tanhf` is neither inlined nor vectorised). The coefficients are
/// the minimax fit on [-9, 9] commonly used for float tanh; beyond it tanh is ±1 in f32.
#[inline(always)]
fn fast_tanh(x: f32) -> f32 {
    let x = x.clamp(-9.0, 9.0);
    let x2 = x * x;
    let p = x2 * -2.760_768_5e-16 + 2.000_188e-13;
    let p = x2 * p + -8.604_672e-11;
    let p = x2 * p + 5.122_297e-8;
    let p = x2 * p + 1.485_722_4e-5;
    let p = x2 * p + 6.372_619_3e-4;
    let p = x2 * p + 4.893_524_6e-3;
    let p = x * p;
    let q = x2 * 1.198_258_4e-6 + 1.185_347_1e-4;
    let q = x2 * q + 2.268_434_6e-3;
    let q = x2 * q + 4.893_525e-3;
    p / q
}

#[inline(always)]
fn activate(a: Activation, xs: &mut [f32]) {
    // Plain loops rather than `for_each` closures: they inline into the AVX2 caller and
    // vectorise there (the closures were compiled apart, for SSE, at 12% of acting time).
    match a {
        Activation::Relu => {
            for x in xs.iter_mut() {
                *x = x.max(0.0);
            }
        }
        Activation::Tanh => {
            for x in xs.iter_mut() {
                *x = fast_tanh(*x);
            }
        }
    }
}

/// The network for acting, on the host.
#[derive(Clone, Debug)]
pub struct HostPolicy {
    arch: PolicyArch,
    /// The linear layers in layout order (layer k holds layout entries 2k and 2k + 1).
    layers: Vec<Dense>,
    /// Layer numbers in `layers` of the actor's and the critic's hidden layers and heads.
    actor: [usize; 3],
    critic: [usize; 3],
    /// `[action_dim]` the Gaussian's log-std (empty for a categorical policy).
    log_std: Vec<f32>,
    /// `[obs_dim]` the observation statistics' mean and `sqrt(var + eps)`, when the policy
    /// normalises observations (empty otherwise), and the normalised row.
    obs_mean: Vec<f32>,
    obs_std: Vec<f32>,
    obs_row: Vec<f32>,
    h1: Vec<f32>,
    h2: Vec<f32>,
    /// Dropout masks drawn per call when acting in training mode (the tutorial's way).
    dropout_rng: u64,
}

impl HostPolicy {
    /// A network of `arch` with all parameters zero; [`HostPolicy::load_flat`] fills it.
    pub fn new(arch: &PolicyArch) -> Result<Self, PolicyError> {
        arch.validate().map_err(PolicyError::BadArch)?;
        let (i, h, a) = (arch.obs_dim, arch.hidden, arch.action.head_outputs());
        let layers = if arch.shared_backbone {
            vec![
                Dense::new(i, h),
                Dense::new(h, h),
                Dense::new(h, a),
                Dense::new(h, 1),
            ]
        } else {
            vec![
                Dense::new(i, h),
                Dense::new(h, h),
                Dense::new(h, a),
                Dense::new(i, h),
                Dense::new(h, h),
                Dense::new(h, 1),
            ]
        };
        let idx = arch.layer_indices();
        Ok(Self {
            arch: arch.clone(),
            layers,
            actor: idx.actor.map(|w| w / 2),
            critic: idx.critic.map(|w| w / 2),
            log_std: vec![0.0; arch.action.head_outputs() * !arch.action.is_discrete() as usize],
            obs_mean: vec![0.0; i * arch.normalize_observations as usize],
            obs_std: vec![1.0; i * arch.normalize_observations as usize],
            obs_row: vec![0.0; i],
            h1: vec![0.0; h],
            h2: vec![0.0; h],
            dropout_rng: 0x9E37_79B9_7F4A_7C15,
        })
    }

    pub fn arch(&self) -> &PolicyArch {
        &self.arch
    }

    pub fn num_params(&self) -> usize {
        self.layers
            .iter()
            .map(|l| l.weight.len() + l.bias.len())
            .sum::<usize>()
            + self.log_std.len()
            + if self.obs_mean.is_empty() {
                0
            } else {
                2 * self.obs_mean.len() + 1
            }
    }

    /// Loads the flat parameter buffer (layout order, as broadcast by the learner).
    pub fn load_flat(&mut self, flat: &[f32]) -> Result<(), PolicyError> {
        let n = self.num_params();
        if flat.len() != n {
            return Err(PolicyError::WrongParamCount {
                expected: n,
                got: flat.len(),
            });
        }
        if let Some(index) = flat.iter().position(|v| !v.is_finite()) {
            return Err(PolicyError::NonFinite { index });
        }
        let layout = self.arch.layout();
        for (k, layer) in self.layers.iter_mut().enumerate() {
            let (w, b) = (&layout[2 * k], &layout[2 * k + 1]);
            layer.load(
                &flat[w.offset..w.offset + w.len],
                &flat[b.offset..b.offset + b.len],
            );
        }
        let idx = self.arch.layer_indices();
        if let Some(i) = idx.log_std {
            let p = &layout[i];
            self.log_std
                .copy_from_slice(&flat[p.offset..p.offset + p.len]);
        }
        if let Some(i) = idx.obs_rms {
            let (mean, var) = (&layout[i], &layout[i + 1]);
            self.obs_mean
                .copy_from_slice(&flat[mean.offset..mean.offset + mean.len]);
            // In f32, as libtorch computes it in the learner's network.
            for (s, v) in self
                .obs_std
                .iter_mut()
                .zip(&flat[var.offset..var.offset + var.len])
            {
                *s = (v + crate::OBS_NORM_EPSILON as f32).sqrt();
            }
        }
        Ok(())
    }

    /// Reseeds the generator of the dropout masks used when acting with `train = true`.
    pub fn seed_dropout(&mut self, seed: u64) {
        self.dropout_rng = seed | 1;
    }

    #[inline(always)]
    fn dropout(&mut self, which: u8, p: f64) {
        let scale = 1.0 / (1.0 - p) as f32;
        let threshold = (p * u32::MAX as f64) as u32;
        let xs = if which == 1 {
            &mut self.h1
        } else {
            &mut self.h2
        };
        for x in xs.iter_mut() {
            // xorshift64*: cheap and good enough for dropout masks.
            self.dropout_rng ^= self.dropout_rng >> 12;
            self.dropout_rng ^= self.dropout_rng << 25;
            self.dropout_rng ^= self.dropout_rng >> 27;
            let r = (self.dropout_rng.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 32) as u32;
            *x = if r < threshold { 0.0 } else { *x * scale };
        }
    }

    /// The trunk (two hidden layers) of net `base` on one observation, into `h2`.
    #[inline(always)]
    fn trunk(&mut self, base: usize, obs: &[f32], train: bool) {
        let act = self.arch.activation;
        let drop = if train { self.arch.dropout } else { 0.0 };
        self.layers[base].forward(obs, &mut self.h1);
        activate(act, &mut self.h1);
        if drop > 0.0 {
            self.dropout(1, drop);
        }
        let (l1, h1, h2) = (&self.layers[base + 1], &self.h1, &mut self.h2);
        l1.forward(h1, h2);
        activate(act, &mut self.h2);
        if drop > 0.0 {
            self.dropout(2, drop);
        }
    }

    /// Forward pass on `n` observations `obs` (`[n * obs_dim]`): the action distribution's
    /// parameters into `params_out` (`[n * param_dim]`: logits, or mean then log-std) and
    /// state values into `values_out` (`[n]`). `train` applies dropout (acting as the
    /// tutorial does, in training mode).
    pub fn infer(
        &mut self,
        obs: &[f32],
        n: usize,
        train: bool,
        params_out: &mut [f32],
        values_out: &mut [f32],
    ) {
        self.dispatch(obs, n, train, params_out, Some(values_out));
    }

    /// The distribution parameters alone of `n` observations, without dropout: the critic
    /// is not evaluated (greedy evaluation needs no values).
    pub fn infer_params(&mut self, obs: &[f32], n: usize, params_out: &mut [f32]) {
        self.dispatch(obs, n, false, params_out, None);
    }

    fn dispatch(
        &mut self,
        obs: &[f32],
        n: usize,
        train: bool,
        params_out: &mut [f32],
        values_out: Option<&mut [f32]>,
    ) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has the features the function is compiled for.
            unsafe { self.infer_avx512(obs, n, train, params_out, values_out) };
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has the features the function is compiled for.
            unsafe { self.infer_avx2(obs, n, train, params_out, values_out) };
            return;
        }
        self.infer_portable(obs, n, train, params_out, values_out);
    }

    /// [`Self::infer`] compiled for AVX2 (8 floats per instruction instead of SSE's 4).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn infer_avx2(
        &mut self,
        obs: &[f32],
        n: usize,
        train: bool,
        params_out: &mut [f32],
        values_out: Option<&mut [f32]>,
    ) {
        self.infer_portable(obs, n, train, params_out, values_out);
    }

    /// [`Self::infer`] compiled for AVX-512: 16 floats per instruction, so a 64-wide layer's
    /// accumulator is 4 registers. The same arithmetic in the same order as the other
    /// paths (separate multiplies and adds, no fused multiply-add): the same bits.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn infer_avx512(
        &mut self,
        obs: &[f32],
        n: usize,
        train: bool,
        params_out: &mut [f32],
        values_out: Option<&mut [f32]>,
    ) {
        self.infer_portable(obs, n, train, params_out, values_out);
    }

    /// Without `values_out` the critic is skipped (evaluation needs only the logits).
    #[inline(always)]
    fn infer_portable(
        &mut self,
        obs: &[f32],
        n: usize,
        train: bool,
        params_out: &mut [f32],
        mut values_out: Option<&mut [f32]>,
    ) {
        let (d, p, h) = (
            self.arch.obs_dim,
            self.arch.action.param_dim(),
            self.arch.action.head_outputs(),
        );
        let shared = self.actor[0] == self.critic[0];
        let mut value = [0f32; 1];
        let normalize = !self.obs_mean.is_empty();
        let mut row = std::mem::take(&mut self.obs_row);
        for r in 0..n {
            let mut x = &obs[r * d..(r + 1) * d];
            if normalize {
                let clip = crate::OBS_NORM_CLIP as f32;
                for ((y, v), (m, s)) in row
                    .iter_mut()
                    .zip(x)
                    .zip(self.obs_mean.iter().zip(&self.obs_std))
                {
                    *y = ((v - m) / s).clamp(-clip, clip);
                }
                x = &row;
            }
            let params = &mut params_out[r * p..(r + 1) * p];
            self.trunk(self.actor[0], x, train);
            self.layers[self.actor[2]].forward(&self.h2, &mut params[..h]);
            params[h..].copy_from_slice(&self.log_std);
            let Some(values) = values_out.as_deref_mut() else {
                continue;
            };
            if !shared {
                self.trunk(self.critic[0], x, train);
            }
            self.layers[self.critic[2]].forward(&self.h2, &mut value);
            values[r] = value[0];
        }
        self.obs_row = row;
    }
}

/// What acts in a collector: the host evaluator here, or libtorch's network in the learner
/// (both read the same architecture and parameters).
pub trait ActingPolicy {
    fn arch(&self) -> &PolicyArch;
    /// As [`HostPolicy::infer`].
    fn act(
        &mut self,
        obs: &[f32],
        n: usize,
        train: bool,
        params_out: &mut [f32],
        values_out: &mut [f32],
    ) -> Result<(), PolicyError>;

    /// The action logits alone, without dropout (for greedy evaluation). By default through
    /// [`ActingPolicy::act`] with `scratch_values` as the values' destination; the host
    /// evaluator skips the critic.
    fn act_params(
        &mut self,
        obs: &[f32],
        n: usize,
        params_out: &mut [f32],
        scratch_values: &mut [f32],
    ) -> Result<(), PolicyError> {
        self.act(obs, n, false, params_out, scratch_values)
    }
}

impl ActingPolicy for HostPolicy {
    fn arch(&self) -> &PolicyArch {
        &self.arch
    }
    fn act(
        &mut self,
        obs: &[f32],
        n: usize,
        train: bool,
        params_out: &mut [f32],
        values_out: &mut [f32],
    ) -> Result<(), PolicyError> {
        self.infer(obs, n, train, params_out, values_out);
        Ok(())
    }
    fn act_params(
        &mut self,
        obs: &[f32],
        n: usize,
        params_out: &mut [f32],
        _scratch_values: &mut [f32],
    ) -> Result<(), PolicyError> {
        self.infer_params(obs, n, params_out);
        Ok(())
    }
}

/// A policy borrowed mutably acts as the policy itself (lets a caller lend its policy to
/// several evaluations in turn).
impl<T: ActingPolicy + ?Sized> ActingPolicy for &mut T {
    fn arch(&self) -> &PolicyArch {
        (**self).arch()
    }
    fn act(
        &mut self,
        obs: &[f32],
        n: usize,
        train: bool,
        params_out: &mut [f32],
        values_out: &mut [f32],
    ) -> Result<(), PolicyError> {
        (**self).act(obs, n, train, params_out, values_out)
    }
    fn act_params(
        &mut self,
        obs: &[f32],
        n: usize,
        params_out: &mut [f32],
        scratch_values: &mut [f32],
    ) -> Result<(), PolicyError> {
        (**self).act_params(obs, n, params_out, scratch_values)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::InitScheme;

    #[test]
    fn fast_tanh_matches_libm() {
        let mut worst = 0f32;
        let mut x = -12.0f32;
        while x < 12.0 {
            worst = worst.max((fast_tanh(x) - x.tanh()).abs());
            x += 0.001;
        }
        assert!(worst < 1e-6, "max error {worst}");
        assert_eq!(fast_tanh(0.0), 0.0);
    }

    /// A host policy of `arch` with a fixed pattern of small weights (every output differs).
    fn patterned(arch: &PolicyArch) -> HostPolicy {
        let mut host = HostPolicy::new(arch).unwrap();
        let flat: Vec<f32> = (0..arch.num_params())
            .map(|i| ((i * 7919 % 1000) as f32 / 1000.0 - 0.5) * 0.4)
            .collect();
        host.load_flat(&flat).unwrap();
        host
    }

    /// Many rows at once give, to the bit, what one row at a time gives, for both trunk
    /// layouts and activations; the logits-only call gives the same logits.
    #[test]
    fn many_rows_equal_row_by_row_and_logits_only() {
        for shared_backbone in [false, true] {
            for activation in [Activation::Tanh, Activation::Relu] {
                let arch = PolicyArch {
                    obs_dim: 4,
                    action: crate::ActionDistribution::Categorical { num_actions: 3 },
                    hidden: 64,
                    activation,
                    dropout: 0.0,
                    shared_backbone,
                    init: InitScheme::TorchDefault,
                    log_std_init: 0.0,
                    normalize_observations: false,
                };
                let mut host = patterned(&arch);
                let n = 13;
                let obs: Vec<f32> = (0..n * 4).map(|i| (i as f32 * 0.37).sin() * 2.0).collect();
                let (mut logits, mut values) = (vec![0f32; n * 3], vec![0f32; n]);
                host.infer(&obs, n, false, &mut logits, &mut values);
                for r in 0..n {
                    let (mut l, mut v) = ([0f32; 3], [0f32; 1]);
                    host.infer(&obs[r * 4..(r + 1) * 4], 1, false, &mut l, &mut v);
                    assert_eq!(&logits[r * 3..(r + 1) * 3], &l, "row {r}");
                    assert_eq!(values[r], v[0], "row {r}");
                }
                let mut only = vec![0f32; n * 3];
                host.infer_params(&obs, n, &mut only);
                assert_eq!(only, logits);
                assert!(values.iter().any(|v| *v != 0.0));
            }
        }
    }

    /// The AVX-512, AVX2 and portable builds of the forward pass give the same bits (the
    /// vector width changes, the arithmetic and its order do not), so an actor's or the
    /// evaluator's actions do not depend on the machine's CPU.
    #[test]
    fn every_instruction_set_gives_the_same_bits() {
        for (hidden, action) in [
            (
                64,
                crate::ActionDistribution::Categorical { num_actions: 3 },
            ),
            (
                48,
                crate::ActionDistribution::DiagGaussian { action_dim: 2 },
            ),
        ] {
            let arch = PolicyArch {
                obs_dim: 6,
                action,
                hidden,
                activation: Activation::Tanh,
                dropout: 0.0,
                shared_backbone: false,
                init: InitScheme::TorchDefault,
                log_std_init: 0.0,
                normalize_observations: false,
            };
            let mut host = patterned(&arch);
            let n = 37;
            let obs: Vec<f32> = (0..n * 6).map(|i| (i as f32 * 0.37).sin() * 2.0).collect();
            let p = action.param_dim();
            let run = |host: &mut HostPolicy, which: u8| {
                let (mut params, mut values) = (vec![0f32; n * p], vec![0f32; n]);
                match which {
                    0 => host.infer_portable(&obs, n, false, &mut params, Some(&mut values)),
                    // SAFETY: each is called only where the CPU has its features.
                    #[cfg(target_arch = "x86_64")]
                    1 => unsafe { host.infer_avx2(&obs, n, false, &mut params, Some(&mut values)) },
                    #[cfg(target_arch = "x86_64")]
                    _ => unsafe {
                        host.infer_avx512(&obs, n, false, &mut params, Some(&mut values))
                    },
                    #[cfg(not(target_arch = "x86_64"))]
                    _ => unreachable!(),
                }
                (params, values)
            };
            let portable = run(&mut host, 0);
            assert!(portable.0.iter().chain(&portable.1).any(|v| *v != 0.0));
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    assert_eq!(run(&mut host, 1), portable, "AVX2, hidden {hidden}");
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    assert_eq!(run(&mut host, 2), portable, "AVX-512, hidden {hidden}");
                }
            }
        }
    }

    /// Dropout in acting zeroes about p of the hidden units and scales the rest.
    #[test]
    fn acting_with_dropout_changes_the_outputs_and_is_seeded() {
        let arch = PolicyArch {
            obs_dim: 4,
            action: crate::ActionDistribution::Categorical { num_actions: 2 },
            hidden: 64,
            activation: Activation::Relu,
            dropout: 0.5,
            shared_backbone: false,
            init: InitScheme::TorchDefault,
            log_std_init: 0.0,
            normalize_observations: false,
        };
        let mut host = patterned(&arch);
        let obs = [0.1f32, 0.2, -0.3, 0.4];
        let (mut l0, mut v0) = ([0f32; 2], [0f32; 1]);
        let (mut l1, mut v1) = ([0f32; 2], [0f32; 1]);
        host.infer(&obs, 1, false, &mut l0, &mut v0);
        host.seed_dropout(3);
        host.infer(&obs, 1, true, &mut l1, &mut v1);
        assert_ne!(l0, l1);
        let (mut l2, mut v2) = ([0f32; 2], [0f32; 1]);
        host.seed_dropout(3);
        host.infer(&obs, 1, true, &mut l2, &mut v2);
        assert_eq!((l1, v1), (l2, v2));
    }
}
