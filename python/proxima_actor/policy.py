"""The policy network in numpy (``policy/src/arch.rs``, ``host.rs``, ``distribution.rs``).

The architecture arrives as the run spec's ``policy_json`` (``PolicyArch`` as serde writes
it); the weights as one flat f32 vector in the fixed parameter order of
``PolicyArch::layout``. :func:`param_layout` computes that order, and the forward pass
looks every tensor up *by name* in it, so entries the Rust side adds (the observation
normaliser's ``obs_rms.mean`` / ``obs_rms.var`` / ``obs_rms.count``) are applied when
present. ``tests/tests/python_actor.rs`` makes the Rust ``HostPolicy`` compute outputs for
random weights and observations and ``python/tests/test_policy.py`` compares.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

#: ``ln(2 pi) / 2``.
HALF_LN_2PI = 0.5 * math.log(2.0 * math.pi)
#: The observation normaliser's epsilon and clip: ``clip((obs - mean) / sqrt(var + eps), ±clip)``.
OBS_RMS_EPSILON = 1e-8
OBS_RMS_CLIP = 10.0
OBS_RMS_PREFIX = "obs_rms."


class PolicyError(ValueError):
    """An architecture or a weights vector this module cannot use."""


@dataclass(frozen=True)
class Distribution:
    """``ActionDistribution``: ``categorical`` over ``size`` actions, or ``diag_gaussian`` over
    ``size`` components (head outputs the mean; a trailing ``log_std`` parameter)."""

    kind: str
    size: int

    @property
    def is_discrete(self) -> bool:
        return self.kind == "categorical"

    @property
    def head_outputs(self) -> int:
        return self.size

    @property
    def param_dim(self) -> int:
        """Distribution parameters per observation: logits, or mean then log-std."""
        return self.size if self.is_discrete else 2 * self.size

    @property
    def action_dim(self) -> int:
        return 1 if self.is_discrete else self.size


@dataclass(frozen=True)
class ParamInfo:
    name: str
    shape: Tuple[int, ...]
    offset: int
    length: int


@dataclass(frozen=True)
class PolicyArch:
    """``PolicyArch`` (the fields the forward pass needs, plus the raw JSON)."""

    obs_dim: int
    action: Distribution
    hidden: int
    activation: str
    dropout: float
    shared_backbone: bool
    raw: Dict[str, Any]

    @staticmethod
    def from_json(text: str) -> "PolicyArch":
        try:
            raw = json.loads(text)
            action = raw["action"]
            kind = action["kind"]
            if kind == "categorical":
                dist = Distribution(kind, int(action["num_actions"]))
            elif kind == "diag_gaussian":
                dist = Distribution(kind, int(action["action_dim"]))
            else:
                raise PolicyError(f"unknown action distribution {kind!r}")
            arch = PolicyArch(
                obs_dim=int(raw["obs_dim"]),
                action=dist,
                hidden=int(raw["hidden"]),
                activation=str(raw["activation"]),
                dropout=float(raw.get("dropout", 0.0)),
                shared_backbone=bool(raw["shared_backbone"]),
                raw=raw,
            )
        except (KeyError, TypeError, json.JSONDecodeError) as e:
            raise PolicyError(f"cannot read the policy architecture: {e!r}") from None
        arch.validate()
        return arch

    def validate(self) -> None:
        if self.obs_dim < 1:
            raise PolicyError("policy needs obs_dim >= 1")
        if self.action.is_discrete and self.action.size < 2:
            raise PolicyError("a categorical policy needs num_actions >= 2")
        if not self.action.is_discrete and self.action.size < 1:
            raise PolicyError("a Gaussian policy needs action_dim >= 1")
        if not 1 <= self.hidden <= 65536:
            raise PolicyError(f"hidden_dimensions must be in 1..=65536, got {self.hidden}")
        if self.activation not in ("relu", "tanh"):
            raise PolicyError(f"unknown activation {self.activation!r}")
        if not 0.0 <= self.dropout < 1.0:
            raise PolicyError(f"dropout must be in [0, 1), got {self.dropout}")


def _with_offsets(shapes: List[Tuple[str, Tuple[int, ...]]]) -> List[ParamInfo]:
    out, offset = [], 0
    for name, shape in shapes:
        n = int(np.prod(shape))
        out.append(ParamInfo(name, tuple(shape), offset, n))
        offset += n
    return out


def base_layout(arch: PolicyArch) -> List[ParamInfo]:
    """``PolicyArch::layout`` without the normaliser: the linear layers (PyTorch names,
    ``weight`` ``[out, in]`` then ``bias`` ``[out]``), then ``log_std`` for a Gaussian."""
    i, h, a = arch.obs_dim, arch.hidden, arch.action.head_outputs
    shapes: List[Tuple[str, Tuple[int, ...]]] = []

    def linear(prefix: str, out: int, inp: int) -> None:
        shapes.append((f"{prefix}.weight", (out, inp)))
        shapes.append((f"{prefix}.bias", (out,)))

    if arch.shared_backbone:
        linear("backbone.layer1", h, i)
        linear("backbone.layer2", h, h)
        linear("actor_head", a, h)
        linear("critic_head", 1, h)
    else:
        linear("actor.layer1", h, i)
        linear("actor.layer2", h, h)
        linear("actor.layer3", a, h)
        linear("critic.layer1", h, i)
        linear("critic.layer2", h, h)
        linear("critic.layer3", 1, h)
    if not arch.action.is_discrete:
        shapes.append(("log_std", (arch.action.size,)))
    return _with_offsets(shapes)


def obs_rms_entries(obs_dim: int) -> List[Tuple[str, Tuple[int, ...]]]:
    """The observation normaliser's non-trainable trailing entries."""
    return [
        (OBS_RMS_PREFIX + "mean", (obs_dim,)),
        (OBS_RMS_PREFIX + "var", (obs_dim,)),
        (OBS_RMS_PREFIX + "count", (1,)),
    ]


def param_layout(arch: PolicyArch, num_params: Optional[int] = None) -> List[ParamInfo]:
    """The parameter order of the weights broadcast. The architecture's JSON may carry its
    own ``parameters`` list (name, shape, offset, len: ``policy.json``'s form), which then
    rules; otherwise the layout is :func:`base_layout`, followed by the observation
    normaliser's entries when the architecture asks for them or when ``num_params`` (the
    run spec's count) is exactly the base count plus theirs."""
    listed = arch.raw.get("parameters")
    if isinstance(listed, list) and listed:
        try:
            return [
                ParamInfo(p["name"], tuple(p["shape"]), int(p["offset"]), int(p["len"]))
                for p in listed
            ]
        except (KeyError, TypeError) as e:
            raise PolicyError(f"bad parameters list in the architecture: {e!r}") from None
    base = base_layout(arch)
    n_base = sum(p.length for p in base)
    extra = obs_rms_entries(arch.obs_dim)
    n_extra = sum(int(np.prod(s)) for _, s in extra)
    # ``normalize_observations`` is PolicyArch's flag; a spec whose count is exactly the
    # base plus the statistics' also has them (an architecture written before the flag).
    wants = bool(arch.raw.get("normalize_observations"))
    if wants or (num_params is not None and num_params == n_base + n_extra):
        shapes = [(p.name, p.shape) for p in base] + extra
        return _with_offsets(shapes)
    return base


def num_params(layout: List[ParamInfo]) -> int:
    return sum(p.length for p in layout)


class NumpyPolicy:
    """The network for acting, in float32 numpy: ``HostPolicy``'s forward pass."""

    def __init__(self, arch: PolicyArch, layout: List[ParamInfo], seed: int = 0) -> None:
        self.arch = arch
        self.layout = layout
        self.num_params = num_params(layout)
        self.by_name = {p.name: p for p in layout}
        if self.arch.shared_backbone:
            self.actor = ["backbone.layer1", "backbone.layer2", "actor_head"]
            self.critic = ["backbone.layer1", "backbone.layer2", "critic_head"]
        else:
            self.actor = ["actor.layer1", "actor.layer2", "actor.layer3"]
            self.critic = ["critic.layer1", "critic.layer2", "critic.layer3"]
        for layer in set(self.actor + self.critic):
            for part in ("weight", "bias"):
                if f"{layer}.{part}" not in self.by_name:
                    raise PolicyError(f"the parameter layout has no {layer}.{part}")
        if not arch.action.is_discrete and "log_std" not in self.by_name:
            raise PolicyError("a Gaussian policy's layout has no log_std")
        self.flat = np.zeros(self.num_params, dtype=np.float32)
        self.tensors: Dict[str, np.ndarray] = {}
        self.dropout_rng = np.random.default_rng(seed)
        self.load_flat(self.flat)

    def load_flat(self, flat: np.ndarray) -> None:
        """Loads a flat parameter vector (layout order, as the learner broadcasts it)."""
        flat = np.asarray(flat, dtype=np.float32)
        if flat.shape != (self.num_params,):
            raise PolicyError(f"weights of {flat.size} parameters, the layout has {self.num_params}")
        if not np.isfinite(flat).all():
            raise PolicyError("the weights hold a non-finite value")
        self.flat = flat.copy()
        self.tensors = {
            p.name: self.flat[p.offset : p.offset + p.length].reshape(p.shape) for p in self.layout
        }
        self._fuse()
        self.obs_mean = self.tensors.get(OBS_RMS_PREFIX + "mean")
        var = self.tensors.get(OBS_RMS_PREFIX + "var")
        # sqrt(var + eps) in f32, then a division, as HostPolicy and libtorch compute it.
        self.obs_std = (
            None if var is None else np.sqrt(var + np.float32(OBS_RMS_EPSILON)).astype(np.float32)
        )

    def _fuse(self) -> None:
        """Three matrices for the whole network, so that one forward pass is three numpy
        matmuls whatever the trunks: with separate actor and critic, layer 1 is both first
        layers side by side (``[obs_dim, 2h]``), layer 2 both second layers as a block
        diagonal (``[2h, 2h]``) and the head both heads as blocks (``[2h, a + 1]``, the
        value last). The zero blocks add exact zeros, so each output is the same sum of
        products as the layer-by-layer pass (up to the order of float additions)."""
        t = self.tensors
        a = self.arch.action.head_outputs
        f32 = np.float32
        if self.arch.shared_backbone:
            w1, b1 = t["backbone.layer1.weight"].T, t["backbone.layer1.bias"]
            w2, b2 = t["backbone.layer2.weight"].T, t["backbone.layer2.bias"]
            w3 = np.concatenate([t["actor_head.weight"].T, t["critic_head.weight"].T], axis=1)
            b3 = np.concatenate([t["actor_head.bias"], t["critic_head.bias"]])
        else:
            h = self.arch.hidden
            w1 = np.concatenate([t["actor.layer1.weight"].T, t["critic.layer1.weight"].T], axis=1)
            b1 = np.concatenate([t["actor.layer1.bias"], t["critic.layer1.bias"]])
            w2 = np.zeros((2 * h, 2 * h), f32)
            w2[:h, :h] = t["actor.layer2.weight"].T
            w2[h:, h:] = t["critic.layer2.weight"].T
            b2 = np.concatenate([t["actor.layer2.bias"], t["critic.layer2.bias"]])
            w3 = np.zeros((2 * h, a + 1), f32)
            w3[:h, :a] = t["actor.layer3.weight"].T
            w3[h:, a:] = t["critic.layer3.weight"].T
            b3 = np.concatenate([t["actor.layer3.bias"], t["critic.layer3.bias"]])
        self.fused = [
            (np.ascontiguousarray(w, dtype=f32), np.ascontiguousarray(b, dtype=f32))
            for w, b in ((w1, b1), (w2, b2), (w3, b3))
        ]

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """``clip((obs - mean) / sqrt(var + 1e-8), -10, 10)`` when the layout has a normaliser."""
        if self.obs_mean is None:
            return obs
        z = (obs - self.obs_mean) / self.obs_std
        return np.clip(z, -OBS_RMS_CLIP, OBS_RMS_CLIP, out=z)

    def _act(self, x: np.ndarray) -> np.ndarray:
        if self.arch.activation == "relu":
            return np.maximum(x, np.float32(0.0), out=x)
        return np.tanh(x, out=x)

    def _dropout(self, x: np.ndarray, train: bool) -> np.ndarray:
        p = self.arch.dropout
        if not train or p <= 0.0:
            return x
        keep = self.dropout_rng.random(x.shape) >= p
        return np.where(keep, x * np.float32(1.0 / (1.0 - p)), np.float32(0.0)).astype(np.float32)

    def forward(
        self, obs: np.ndarray, train: bool = False, values: bool = True
    ) -> Tuple[np.ndarray, Optional[np.ndarray]]:
        """``obs`` ``[n, obs_dim]`` -> (distribution parameters ``[n, param_dim]``: logits,
        or mean then log-std; state values ``[n]``, or None when ``values`` is False).
        ``train`` applies dropout, as acting in the tutorial's training mode does."""
        x = np.asarray(obs, dtype=np.float32).reshape(-1, self.arch.obs_dim)
        x = self.normalize(x)
        (w1, b1), (w2, b2), (w3, b3) = self.fused
        h = x @ w1
        h += b1
        h = self._dropout(self._act(h), train)
        h2 = h @ w2
        h2 += b2
        h2 = self._dropout(self._act(h2), train)
        out = h2 @ w3
        out += b3
        a = self.arch.action.head_outputs
        if self.arch.action.is_discrete:
            head = out[:, :a]
        else:
            head = np.empty((out.shape[0], 2 * a), np.float32)
            head[:, :a] = out[:, :a]
            head[:, a:] = self.tensors["log_std"]
        return head, (out[:, a].copy() if values else None)


# --- action distributions (``policy/src/distribution.rs``), vectorised over rows --------


def log_softmax(logits: np.ndarray) -> np.ndarray:
    """``logits - max - ln(sum exp(logits - max))`` per row (float64 inside)."""
    z = logits.astype(np.float64)
    m = z.max(axis=1, keepdims=True)
    return z - (m + np.log(np.exp(z - m).sum(axis=1, keepdims=True)))


def sample(
    dist: Distribution, params: np.ndarray, rng: np.random.Generator
) -> Tuple[np.ndarray, np.ndarray]:
    """Draws one action per row: (actions ``[n, action_dim]`` float32, log-probabilities
    ``[n]`` float32, of the action as drawn: a Gaussian sample before any clipping). A
    categorical draw inverts the CDF at one uniform per row, as the Rust ``sample``."""
    n = params.shape[0]
    if dist.is_discrete:
        z = params - params.max(axis=1, keepdims=True)
        e = np.exp(z)
        cdf = np.cumsum(e, axis=1)
        total = cdf[:, -1]
        u = rng.random(n, dtype=np.float32) * total
        a = (cdf <= u[:, None]).sum(axis=1)
        np.minimum(a, dist.size - 1, out=a)
        logp = z[np.arange(n), a] - np.log(total)
        return a.astype(np.float32).reshape(n, 1), logp.astype(np.float32, copy=False)
    d = dist.size
    mean, log_std = params[:, :d], params[:, d:]
    noise = rng.standard_normal((n, d), dtype=np.float32)
    actions = mean + np.exp(log_std) * noise
    # log N(a; mean, std) = -z^2/2 - log_std - ln(2 pi)/2 with z = the noise drawn.
    logp = (-0.5 * noise * noise - log_std - np.float32(HALF_LN_2PI)).sum(axis=1)
    return actions.astype(np.float32, copy=False), logp.astype(np.float32, copy=False)


def log_prob(dist: Distribution, params: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """``log pi(action)`` per row; a discrete action is its index as a float."""
    n = params.shape[0]
    if dist.is_discrete:
        idx = np.asarray(actions).reshape(n).astype(np.int64)
        return log_softmax(params)[np.arange(n), idx].astype(np.float32)
    d = dist.size
    mean = params[:, :d].astype(np.float64)
    log_std = params[:, d:].astype(np.float64)
    z = (np.asarray(actions, dtype=np.float64).reshape(n, d) - mean) * np.exp(-log_std)
    return (-0.5 * z * z - log_std - HALF_LN_2PI).sum(axis=1).astype(np.float32)


def entropy(dist: Distribution, params: np.ndarray) -> np.ndarray:
    """Entropy per row, in nats."""
    if dist.is_discrete:
        logp = log_softmax(params)
        return (-(np.exp(logp) * logp).sum(axis=1)).astype(np.float32)
    d = dist.size
    return (0.5 + HALF_LN_2PI + params[:, d:].astype(np.float64)).sum(axis=1).astype(np.float32)


def greedy(dist: Distribution, params: np.ndarray) -> np.ndarray:
    """The greedy action per row ``[n, action_dim]``: the first most probable index, or the
    mean."""
    if dist.is_discrete:
        return params.argmax(axis=1).astype(np.float32).reshape(-1, 1)
    return params[:, : dist.size].astype(np.float32).copy()
