"""The command line: exit codes, signals, clean-up."""

import os
import signal
import subprocess
import sys
import time

from proxima_actor.run import leftover_files, run_root


def _start(*args):
    # toy_envs lives beside this file: the actor imports it by its entry point.
    here = os.path.dirname(os.path.abspath(__file__))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([here, os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen([sys.executable, "-m", "proxima_actor", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_sigterm_while_waiting_for_a_learner_exits_0_and_cleans_up():
    run = f"pycli{os.getpid()}"
    p = _start("--run", run, "--learner-timeout", "60")
    start = time.monotonic()
    while not (run_root(run) / "services").is_dir() and time.monotonic() - start < 20:
        time.sleep(0.02)
    time.sleep(0.2)
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=10) == 0, p.stderr.read()
    assert time.monotonic() - t0 < 2.0
    assert leftover_files(run) == []


def test_bad_arguments_exit_2():
    for args in (["--run", "x", "--learner-timeout", "0"], ["--actor-id", "1"],
                 ["--run", "x", "--import", "no_such_module_here"]):
        p = _start(*args)
        out, err = p.communicate(timeout=30)
        assert p.returncode == 2, (args, err)


def test_bad_run_name_is_a_bad_argument():
    p = _start("--run", "a b", "--learner-timeout", "1")
    _, err = p.communicate(timeout=30)
    assert p.returncode == 2
    assert "bad run name 'a b'" in err.strip().splitlines()[-1]


def _stand_in_run(env_id, arch, extra=(), until=None, timeout=60):
    """Starts an actor against a stand-in learner that publishes weights version 0; returns
    (exit code, stderr, rollouts received)."""
    import numpy as np
    from standin import StandInLearner
    from proxima_actor.run import leave_run

    run = f"pyst{os.getpid()}{len(extra)}"
    learner = StandInLearner(run, env_id, arch)
    p = _start("--run", run, "--learner-timeout", "30", *extra)
    got = 0
    try:
        rng = np.random.default_rng(0)
        learner.publish_weights(0, rng.uniform(-0.3, 0.3, learner.num_params).astype(np.float32))
        start = time.monotonic()
        while p.poll() is None and time.monotonic() - start < timeout:
            learner.republish()
            got += learner.drain_rollouts()
            if until is not None and until(got):
                learner.stop()
                until = None
            time.sleep(0.01)
        code = p.wait(timeout=10)
        return code, p.stderr.read(), got
    finally:
        if p.poll() is None:
            p.kill()
        learner.close()
        del learner
        leave_run(run)
        assert leftover_files(run) == []


CORRIDOR = {"obs_dim": 2, "action": {"kind": "categorical", "num_actions": 2}, "hidden": 8,
            "activation": "tanh", "dropout": 0.0, "shared_backbone": False, "init": "orthogonal",
            "log_std_init": 0.0}


def test_a_stop_from_the_learner_ends_the_actor_with_0():
    code, err, got = _stand_in_run("toy_envs:Corridor", CORRIDOR, until=lambda n: n >= 1)
    assert code == 0, err
    assert got == 1, "segments_per_version 1: one rollout per weights version"


def test_an_environment_that_raises_ends_the_actor_with_its_last_traceback_line():
    code, err, _ = _stand_in_run("toy_envs:Exploding", CORRIDOR)
    assert code == 1
    lines = err.strip().splitlines()
    assert "Traceback (most recent call last):" in err
    assert lines[-1] == (
        "actor 0: error: environment toy_envs:Exploding raised RuntimeError: the simulator exploded"
    ), err


def test_a_spec_that_does_not_fit_the_environment_exits_2():
    code, err, _ = _stand_in_run("CartPole-v1", CORRIDOR)  # obs_dim 2 against CartPole's 4
    assert code == 2
    assert "run spec mismatch: CartPole-v1 observations have 4 values here, the learner says 2" in err
