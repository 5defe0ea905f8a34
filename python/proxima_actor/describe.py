"""``python -m proxima_actor.describe ENV``: what a learner needs to know about an environment
that only Python can step, as one JSON object on stdout.

For a run on a Python environment the Rust side cannot call ``proxima_envs::make``; launch
(or the learner) can run this once before it starts anything and build the run spec, the
policy architecture and the validation bounds from it:

``{"env_id", "obs_dim", "obs_low", "obs_high", "action": {"kind": "discrete", "n"} or
{"kind": "box", "dim", "low", "high"}, "max_episode_steps", "reward_threshold",
"reward_low", "reward_high"}``; unbounded values are ``null`` (JSON has no infinity), as is
a missing time limit or threshold. Gymnasium 1.x environments declare no reward range, so
``reward_low``/``reward_high`` are null unless the environment has a ``reward_range``
attribute. Exit code 2 with a one-line message when the environment cannot be made.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys

import numpy as np

from .envs import distribution_for, make_vec_env, obs_dim_of


def _bounds(a) -> list:
    return [None if not math.isfinite(float(v)) else float(v) for v in np.asarray(a, dtype=np.float64).ravel()]


def describe(env_id: str, max_episode_steps=None) -> dict:
    envs = make_vec_env(env_id, 1, max_episode_steps)
    try:
        obs_space, act_space = envs.single_observation_space, envs.single_action_space
        dist = distribution_for(act_space)
        spec = getattr(envs, "spec", None)
        single = envs.envs[0] if hasattr(envs, "envs") else None
        env_spec = getattr(single, "spec", None) or spec
        reward_range = getattr(getattr(single, "unwrapped", None), "reward_range", None)
        out = {
            "env_id": env_id,
            "obs_dim": obs_dim_of(obs_space),
            "obs_low": _bounds(obs_space.low),
            "obs_high": _bounds(obs_space.high),
            "action": (
                {"kind": "discrete", "n": dist.size}
                if dist.is_discrete
                else {"kind": "box", "dim": dist.size, "low": _bounds(act_space.low), "high": _bounds(act_space.high)}
            ),
            "max_episode_steps": max_episode_steps
            or (env_spec.max_episode_steps if env_spec is not None else None),
            "reward_threshold": env_spec.reward_threshold if env_spec is not None else None,
            "reward_low": None,
            "reward_high": None,
        }
        if reward_range is not None:
            lo, hi = reward_range
            out["reward_low"] = float(lo) if math.isfinite(lo) else None
            out["reward_high"] = float(hi) if math.isfinite(hi) else None
        return out
    finally:
        envs.close()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m proxima_actor.describe", description=__doc__.split("\n\n")[0])
    p.add_argument("env", help="a registered id, 'module:Id', or the entry point 'module:Class'")
    p.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE")
    p.add_argument("--max-episode-steps", type=int, default=None)
    a = p.parse_args(argv)
    try:
        for m in a.imports:
            importlib.import_module(m)
        print(json.dumps(describe(a.env, a.max_episode_steps)))
    except Exception as e:
        print(f"describe: error: {a.env}: {type(e).__name__}: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
