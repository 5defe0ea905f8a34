"""Load a proxima policy in plain PyTorch and play greedy CartPole-v1 episodes with it.

    scripts/pytorch-env examples/pytorch/load_policy.py runs/demo/checkpoint --episodes 100

A checkpoint directory holds policy.json (the architecture) and policy.safetensors (one
float32 tensor per parameter, with PyTorch's names and shapes). This script rebuilds the
network from nn.Linear layers named as in the JSON, loads the weights strictly (every name
and shape must match), and plays episodes on Gymnasium's own environment, choosing
action = argmax(logits) at every step.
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


class ActorCritic(nn.Module):
    """The network of policy.json's "arch": returns (logits [N, actions], value [N])."""

    def __init__(self, arch):
        super().__init__()
        d, h, a = arch["obs_dim"], arch["hidden"], arch["num_actions"]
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

    def forward(self, obs):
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


def play(model, env_id, episodes, seed):
    """Returns of `episodes` greedy episodes, episode i reset with seed + i."""
    env = gym.make(env_id)
    returns = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        total, done = 0.0, False
        while not done:
            with torch.no_grad():
                logits, _ = model(torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0))
            obs, reward, terminated, truncated, _ = env.step(int(logits.argmax(dim=-1)))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    return np.array(returns)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("checkpoint", type=Path, help="directory with policy.json and policy.safetensors")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    parser.add_argument("--threshold", type=float, default=475.0, help="solved threshold of the mean")
    parser.add_argument("--require-solved", action="store_true",
                        help="exit 1 unless the mean return reaches the threshold")
    args = parser.parse_args()
    try:
        model, spec = load_policy(args.checkpoint)
    except (OSError, ValueError, KeyError, RuntimeError) as e:
        print(f"load_policy: error: {args.checkpoint}: {e}", file=sys.stderr)
        return 2
    arch = spec["arch"]
    n_params = sum(p.numel() for p in model.parameters())
    print(f"policy: {args.checkpoint} ({spec['env_id']}, hidden {arch['hidden']}, "
          f"{arch['activation']}, {'shared backbone' if arch['shared_backbone'] else 'separate actor and critic'}, "
          f"{n_params} parameters)")
    returns = play(model, spec["env_id"], args.episodes, args.seed)
    print(f"episodes: {len(returns)} on gymnasium {gym.__version__} {spec['env_id']} "
          f"(seeds {args.seed}..{args.seed + args.episodes - 1})")
    print(f"mean return: {returns.mean():.2f}")
    print(f"std:         {returns.std():.2f}")
    print(f"min:         {returns.min():.0f}")
    print(f"max:         {returns.max():.0f}")
    solved = returns.mean() >= args.threshold
    print(f"solved (mean >= {args.threshold:g}): {'yes' if solved else 'no'}")
    return 0 if solved or not args.require_solved else 1


if __name__ == "__main__":
    sys.exit(main())
