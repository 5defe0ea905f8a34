"""The command line: exit codes, signals, clean-up."""

import os
import signal
import subprocess
import sys
import time

from proxima_actor.run import leftover_files, run_root


def _start(*args):
    return subprocess.Popen([sys.executable, "-m", "proxima_actor", *args],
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
