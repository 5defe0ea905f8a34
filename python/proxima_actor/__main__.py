"""``python -m proxima_actor``: an actor process of a proxima run, in Python.

Exit codes as the Rust ``actor``: 0 stopped by the learner (or interrupted), 2 bad
arguments or a run spec this actor cannot follow, 1 any other failure. On a failure the
last line on stderr is ``actor N: error: ...`` (for an environment that raised, the
exception's type and message: the Python traceback's last line, printed in full above).
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import sys
import traceback

from . import actor as act
from . import services as svc
from .collect import EnvFailure
from .run import RunError, validate_run_name


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="python -m proxima_actor",
        description=(
            "An actor process of a proxima run, in Python: steps Gymnasium environments with "
            "the newest policy it has and publishes rollouts to the run's Rust learner over "
            "iceoryx2 shared memory. Start it with the same --run as the learner, before or "
            "after it."
        ),
    )
    p.add_argument("--run", required=True, help="run name (the learner's --run)")
    p.add_argument(
        "--actor-id", type=int, default=0, help="this actor's id, 0..N-1 where N is the learner's --actors"
    )
    p.add_argument(
        "--learner-timeout",
        type=float,
        default=60.0,
        help="seconds to wait for a learner (or for new weights) before giving up (default 60)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress messages")
    p.add_argument(
        "--import",
        dest="imports",
        action="append",
        default=[],
        metavar="MODULE",
        help="import MODULE first (a package that registers Gymnasium environments); repeatable",
    )
    p.add_argument(
        "--env",
        default=None,
        metavar="ID_OR_ENTRY_POINT",
        help="step this environment instead of the run spec's env_id: a registered id, "
        "'module:Id', or the entry point 'module:Class' of an unregistered gymnasium.Env "
        "(its spaces must match the spec)",
    )
    p.add_argument(
        "--max-episode-steps",
        type=int,
        default=None,
        help="time limit for an environment that has none (a gymnasium TimeLimit)",
    )
    p.add_argument(
        "--evaluator",
        action="store_true",
        help="act as the run's evaluator instead: play greedy episodes of the weights versions "
        "the learner asks for and publish their returns (see proxima_actor.evaluator)",
    )
    args = p.parse_args(argv)
    if not (args.learner_timeout > 0 and math.isfinite(args.learner_timeout)):
        p.error("--learner-timeout must be a positive number of seconds")
    if args.actor_id < 0 or args.actor_id >= 2**32:
        p.error("--actor-id must be in 0..2^32")
    try:
        validate_run_name(args.run)
    except RunError as e:
        p.error(str(e))
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    os.umask(0o077)
    try:
        for module in args.imports:
            importlib.import_module(module)
    except Exception as e:
        print(f"actor {args.actor_id}: error: --import {module}: {type(e).__name__}: {e}", file=sys.stderr)
        return 2
    act.Shutdown.install()
    opts = act.ActorOptions(
        run=args.run,
        actor_id=args.actor_id,
        learner_timeout_s=args.learner_timeout,
        quiet=args.quiet,
        env_override=args.env,
        max_episode_steps=args.max_episode_steps,
    )
    code = 0
    try:
        if args.evaluator:
            from . import evaluator

            evaluator.run_evaluator(opts)
        else:
            act.run_actor(opts)
    except act.SpecMismatch as e:
        print(f"actor {args.actor_id}: error: run spec mismatch: {e}", file=sys.stderr)
        code = 2
    except act.ActorError as e:
        print(f"actor {args.actor_id}: error: {e}", file=sys.stderr)
        code = 1
    except (svc.ProtocolError, RunError) as e:
        print(f"actor {args.actor_id}: error: {e}", file=sys.stderr)
        code = 1
    except EnvFailure as e:
        traceback.print_exception(type(e.__cause__), e.__cause__, e.__cause__.__traceback__)
        print(f"actor {args.actor_id}: error: {e}", file=sys.stderr)
        code = 1
    except Exception as e:
        traceback.print_exc()
        print(f"actor {args.actor_id}: error: {type(e).__name__}: {e}", file=sys.stderr)
        code = 1
    finally:
        try:
            from .run import leave_run

            leave_run(args.run)
        except Exception as e:
            print(f"actor {args.actor_id}: {e}", file=sys.stderr)
    sys.stdout.flush()
    sys.stderr.flush()
    return code


if __name__ == "__main__":
    sys.exit(main())
