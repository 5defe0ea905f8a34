"""Load a proxima policy in plain PyTorch and play greedy episodes on Gymnasium's own environment.

    scripts/pytorch-env examples/pytorch/load_policy.py runs/demo/checkpoint --episodes 100

A checkpoint directory holds policy.json (the architecture) and policy.safetensors (one
float32 tensor per parameter, with PyTorch's names and shapes). This script rebuilds the
network from nn.Linear layers named as in the JSON, loads the weights strictly (every name
and shape must match), and plays episodes of the JSON's env_id made by gymnasium.make:

- a categorical policy (Discrete actions) plays action = argmax(logits);
- a diagonal Gaussian policy (Box actions) plays its mean, clipped to the action space (the
  actor head outputs the mean; the trailing log_std parameter is the log standard deviation
  used only when sampling);
- a policy that normalises observations (arch.normalize_observations) applies its saved
  statistics first: obs = clip((obs - obs_rms.mean) / sqrt(obs_rms.var + 1e-8), -10, 10).

It reports the mean, standard deviation, min and max of the returns and whether the mean
reaches the environment's threshold (--threshold; default Gymnasium's reward_threshold, or
-200 for Pendulum-v1, which has none).
"""

import argparse
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from safetensors.torch import load_file
from torch import nn

ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh}
# proxima's threshold where Gymnasium has none.
THRESHOLDS = {"Pendulum-v1": -200.0}
OBS_NORM_EPSILON = 1e-8
OBS_NORM_CLIP = 10.0


class Backbone(nn.Module):
    """layer1 -> act -> dropout -> layer2 -> act -> dropout."""

    def __init__(self, n_in, hidden, activation, dropout):
        super().__init__()
        self.layer1 = nn.Linear(n_in, hidden)
        self.layer2 = nn.Linear(hidden, hidden)
        self.act = ACTIVATIONS[activation]()
        # Dropout has no weights and is off in eval mode: it only matters while training.
        self.dropout = nn.Dropout(dropout)

    def forward(self, x):
        x = self.dropout(self.act(self.layer1(x)))
        return self.dropout(self.act(self.layer2(x)))


class Mlp(Backbone):
    """The backbone followed by layer3: a separate actor or critic network."""

    def __init__(self, n_in, hidden, n_out, activation, dropout):
        super().__init__(n_in, hidden, activation, dropout)
        self.layer3 = nn.Linear(hidden, n_out)

    def forward(self, x):
        return self.layer3(super().forward(x))


class ObsNormalizer(nn.Module):
    """obs_rms.{mean, var, count}: running statistics saved with the policy, not trained."""

    def __init__(self, obs_dim):
        super().__init__()
        self.register_buffer("mean", torch.zeros(obs_dim))
        self.register_buffer("var", torch.ones(obs_dim))
        self.register_buffer("count", torch.zeros(1))

    def forward(self, obs):
        z = (obs - self.mean) / torch.sqrt(self.var + OBS_NORM_EPSILON)
        return torch.clamp(z, -OBS_NORM_CLIP, OBS_NORM_CLIP)


def action_head(arch):
    """("categorical", num_actions) or ("diag_gaussian", action_dim) from policy.json's arch."""
    action = arch.get("action")
    if action is None:  # policy.json files from before continuous actions
        return "categorical", arch["num_actions"]
    kind = action["kind"]
    if kind == "categorical":
        return kind, action["num_actions"]
    if kind == "diag_gaussian":
        return kind, action["action_dim"]
    raise ValueError(f"unknown action distribution {kind!r}")


class ActorCritic(nn.Module):
    """The network of policy.json's "arch": returns (head [N, outputs], value [N]), the head
    being the logits of a categorical policy or the mean of a Gaussian one."""

    def __init__(self, arch):
        super().__init__()
        d, h = arch["obs_dim"], arch["hidden"]
        self.kind, a = action_head(arch)
        act, p = arch["activation"], arch["dropout"]
        self.shared = arch["shared_backbone"]
        if self.shared:
            # backbone.layer{1,2}, actor_head, critic_head
            self.backbone = Backbone(d, h, act, p)
            self.actor_head = nn.Linear(h, a)
            self.critic_head = nn.Linear(h, 1)
        else:
            # actor.layer{1,2,3}, critic.layer{1,2,3}
            self.actor = Mlp(d, h, a, act, p)
            self.critic = Mlp(d, h, 1, act, p)
        if self.kind == "diag_gaussian":
            # The log standard deviation, one per action component, independent of obs.
            self.log_std = nn.Parameter(torch.zeros(a))
        self.obs_rms = ObsNormalizer(d) if arch.get("normalize_observations", False) else None

    def forward(self, obs):
        if self.obs_rms is not None:
            obs = self.obs_rms(obs)
        if self.shared:
            z = self.backbone(obs)
            return self.actor_head(z), self.critic_head(z).squeeze(-1)
        return self.actor(obs), self.critic(obs).squeeze(-1)


def load_policy(checkpoint: Path):
    """The network of a checkpoint directory, in eval mode, and its policy.json."""
    spec = json.loads((checkpoint / "policy.json").read_text())
    if spec.get("format") != "proxima-policy-v1":
        raise ValueError(f"policy.json has format {spec.get('format')!r}")
    model = ActorCritic(spec["arch"])
    # strict=True: a missing, extra or differently shaped tensor is an error.
    model.load_state_dict(load_file(checkpoint / "policy.safetensors"), strict=True)
    return model.eval(), spec


def check_spaces(model, arch, env):
    """A clear error when the policy does not fit the environment's spaces."""
    obs_shape = env.observation_space.shape
    if obs_shape != (arch["obs_dim"],):
        raise ValueError(f"the policy takes {arch['obs_dim']} observation values, "
                         f"{env.spec.id} gives shape {obs_shape}")
    kind, n = action_head(arch)
    space = env.action_space
    if kind == "categorical":
        if not isinstance(space, gym.spaces.Discrete) or space.n != n:
            raise ValueError(f"a categorical policy over {n} actions cannot act in {space}")
    elif not isinstance(space, gym.spaces.Box) or space.shape != (n,):
        raise ValueError(f"a Gaussian policy over {n} components cannot act in {space}")


def greedy_actions(model, obs, space):
    """argmax(logits), or the Gaussian's mean clipped to the Box, for a batch [N, obs_dim]."""
    with torch.no_grad():
        head, _ = model(torch.as_tensor(np.asarray(obs), dtype=torch.float32))
    if model.kind == "categorical":
        return [int(a) for a in head.argmax(dim=-1)]
    mean = head.numpy().astype(space.dtype)
    return list(np.clip(mean, space.low, space.high))


def play(model, spec, episodes, seed):
    """Returns and lengths of `episodes` greedy episodes, episode i played on its own
    gymnasium.make(env_id) reset with seed + i; the live ones step together (one forward
    pass per step for all of them)."""
    envs = [gym.make(spec["env_id"]) for _ in range(episodes)]
    check_spaces(model, spec["arch"], envs[0])
    space = envs[0].action_space
    obs = [env.reset(seed=seed + i)[0] for i, env in enumerate(envs)]
    returns, lengths = np.zeros(episodes), np.zeros(episodes, dtype=np.int64)
    live = list(range(episodes))
    while live:
        actions = greedy_actions(model, [obs[i] for i in live], space)
        still = []
        for i, action in zip(live, actions):
            obs[i], reward, terminated, truncated, _ = envs[i].step(action)
            returns[i] += float(reward)
            lengths[i] += 1
            if not (terminated or truncated):
                still.append(i)
        live = still
    threshold = envs[0].spec.reward_threshold
    for env in envs:
        env.close()
    return returns, lengths, threshold


def main():
    # The network is tiny: one thread is fastest (several spin against each other on a
    # loaded machine, 100x slower here).
    torch.set_num_threads(1)
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("checkpoint", type=Path, help="directory with policy.json and policy.safetensors")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    parser.add_argument("--threshold", type=float, default=None,
                        help="solved threshold of the mean (default: Gymnasium's reward_threshold; "
                             "-200 for Pendulum-v1)")
    parser.add_argument("--require-solved", action="store_true",
                        help="exit 1 unless the mean return reaches the threshold")
    parser.add_argument("--without-normalization", action="store_true",
                        help="for comparison only: ignore the saved observation statistics "
                             "(what a loader that forgets them gets)")
    args = parser.parse_args()
    try:
        model, spec = load_policy(args.checkpoint)
    except (OSError, ValueError, KeyError, RuntimeError) as e:
        print(f"load_policy: error: {args.checkpoint}: {e}", file=sys.stderr)
        return 2
    arch = spec["arch"]
    kind, n = action_head(arch)
    n_params = sum(t.numel() for t in model.state_dict().values())
    norm = ", observations normalised" if model.obs_rms is not None else ""
    if args.without_normalization and model.obs_rms is not None:
        model.obs_rms = None
        norm = ", its observation statistics IGNORED (--without-normalization)"
    head = (f"categorical over {n} actions" if kind == "categorical"
            else f"diagonal Gaussian over {n} dimensions")
    print(f"policy: {args.checkpoint} ({spec['env_id']}, hidden {arch['hidden']}, "
          f"{arch['activation']}, {'shared backbone' if arch['shared_backbone'] else 'separate actor and critic'}, "
          f"{head}{norm}, "
          f"{n_params} parameters)")
    try:
        returns, lengths, gym_threshold = play(model, spec, args.episodes, args.seed)
    except ValueError as e:
        print(f"load_policy: error: {e}", file=sys.stderr)
        return 2
    print(f"episodes: {len(returns)} on gymnasium {gym.__version__} {spec['env_id']} "
          f"(seeds {args.seed}..{args.seed + args.episodes - 1})")
    print(f"mean return: {returns.mean():.2f}")
    print(f"std:         {returns.std():.2f}")
    print(f"min:         {returns.min():.2f}")
    print(f"max:         {returns.max():.2f}")
    print(f"mean length: {lengths.mean():.1f}")
    threshold = args.threshold
    if threshold is None:
        threshold = gym_threshold if gym_threshold is not None else THRESHOLDS.get(spec["env_id"])
    if threshold is None:
        print("solved: no threshold known (give --threshold)")
        return 1 if args.require_solved else 0
    solved = returns.mean() >= threshold
    print(f"solved (mean >= {threshold:g}): {'yes' if solved else 'no'}")
    return 0 if solved or not args.require_solved else 1


if __name__ == "__main__":
    sys.exit(main())
