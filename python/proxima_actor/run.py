"""Isolation of one training run (``protocol/src/run.rs``): the iceoryx2 configuration a run
name gives (shared-memory prefix ``px_<run>.``, root path ``/tmp/px/<run>/``), opening a
node in it, and leaving the run (the run's last process removes its files)."""

from __future__ import annotations

import fcntl
import gc
import os
import re
import shutil
from pathlib import Path
from typing import List

import iceoryx2 as iox

#: ``run::RUNS_ROOT``.
RUNS_ROOT = "/tmp/px"
#: ``run::SHM_DIR``.
SHM_DIR = "/dev/shm"
#: ``run::MAX_RUN_NAME_LEN``.
MAX_RUN_NAME_LEN = 24
#: ``run::MAX_NODE_NAME_LEN``.
MAX_NODE_NAME_LEN = 64

_RUN_NAME = re.compile(r"^[A-Za-z0-9_-]+$")
_NODE_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")
_logging_set = False


class RunError(RuntimeError):
    """A run name, node or run file problem."""


def validate_run_name(run: str) -> None:
    """1 to 24 characters, each ``[A-Za-z0-9_-]`` (the event sockets' paths must fit)."""
    if not run:
        raise RunError(f"bad run name {run!r}: it is empty")
    if len(run) > MAX_RUN_NAME_LEN:
        raise RunError(f"bad run name {run!r}: it has {len(run)} characters (at most 24)")
    if not _RUN_NAME.match(run):
        raise RunError(f"bad run name {run!r}: use only [A-Za-z0-9_-]")


#: Names this process's domain of a run (one run on several hosts, the bridge's): unset or
#: empty is the default domain; otherwise the prefix is ``px_<run>+<domain>.`` and the root
#: ``/tmp/px/<run>+<domain>/``, as ``run::DOMAIN_ENV`` on the Rust side.
DOMAIN_ENV = "PROXIMA_DOMAIN"


def domain_from_env():
    d = os.environ.get(DOMAIN_ENV, "")
    return d or None


def validate_domain(run: str, domain: str) -> None:
    if not domain or not _RUN_NAME.match(domain):
        raise RunError(f"bad domain {domain!r} ({DOMAIN_ENV}) for run {run!r}: use [A-Za-z0-9_-]")
    if len(run) + 1 + len(domain) > MAX_RUN_NAME_LEN:
        raise RunError(
            f"run {run!r} with domain {domain!r} ({DOMAIN_ENV}) exceeds {MAX_RUN_NAME_LEN} characters"
        )


def _domain_name(run: str, domain) -> str:
    return run if domain is None else f"{run}+{domain}"


def shm_prefix(run: str, domain=None) -> str:
    """``px_<run>.`` (``px_<run>+<domain>.`` in a domain): the ``.`` keeps run ``a``'s prefix
    from matching run ``a_b``'s files."""
    return f"px_{_domain_name(run, domain)}."


def run_root(run: str, domain=None) -> Path:
    """``/tmp/px/<run>``: the run's iceoryx2 root (services, nodes, event sockets)."""
    return Path(RUNS_ROOT) / _domain_name(run, domain)


def iceoryx_config(run: str, domain=None):
    """iceoryx2's default configuration (no config file) with the run's prefix and root
    (in ``domain``, if given)."""
    validate_run_name(run)
    if domain is not None:
        validate_domain(run, domain)
    cfg = iox.config.default()
    cfg.global_cfg.prefix = iox.FileName.new(shm_prefix(run, domain))
    cfg.global_cfg.root_path = iox.Path.new(f"{run_root(run, domain)}/")
    return cfg


def init_logging() -> None:
    """iceoryx2's log level: ``IOX2_LOG_LEVEL`` if set, else Error (as the Rust side)."""
    global _logging_set
    if not _logging_set:
        iox.set_log_level_from_env_or(iox.LogLevel.Error)
        _logging_set = True


def open_node(run: str, name: str):
    """A node of the run, with iceoryx2's signal handling off (the actor owns SIGINT and
    SIGTERM) and the run's root closed to other users, as ``run::open_node``."""
    init_logging()
    domain = domain_from_env()
    cfg = iceoryx_config(run, domain)
    if not (1 <= len(name) <= MAX_NODE_NAME_LEN and _NODE_NAME.match(name)):
        raise RunError(f"bad node name {name!r}: 1 to 64 characters of [A-Za-z0-9_.-]")
    try:
        node = (
            iox.NodeBuilder.new()
            .name(iox.NodeName.new(name))
            .config(cfg)
            .signal_handling_mode(iox.SignalHandlingMode.Disabled)
            .create(iox.ServiceType.Ipc)
        )
    except Exception as e:  # iceoryx2 raises its own exception types
        raise RunError(f"run '{run}': cannot create node {name!r}: {e!r}") from None
    try:
        os.chmod(run_root(run, domain), 0o700)
    except OSError:
        pass
    return node


def _shm_files(run: str) -> List[Path]:
    prefix = shm_prefix(run, domain_from_env())
    try:
        return sorted(Path(SHM_DIR) / n for n in os.listdir(SHM_DIR) if n.startswith(prefix))
    except OSError:
        return []


def leftover_files(run: str) -> List[Path]:
    """Everything the run has on disk: its shm files and its root with all below it."""
    try:
        validate_run_name(run)
    except RunError:
        return []
    out = _shm_files(run)
    root = run_root(run, domain_from_env())
    if os.path.lexists(root):
        below = []
        for dirpath, dirnames, filenames in os.walk(root):
            below += [Path(dirpath) / n for n in dirnames + filenames]
        out += sorted(below) + [root]
    return out


def remove_run_files(run: str) -> int:
    """Deletes the run's shm files and root directory; call only when no process of the
    run is left. Returns how many files and directories went."""
    validate_run_name(run)
    removed = 0
    for p in _shm_files(run):
        try:
            p.unlink()
            removed += 1
        except FileNotFoundError:
            pass
    root = run_root(run, domain_from_env())
    if os.path.lexists(root):
        count = 1 + sum(len(d) + len(f) for _, d, f in os.walk(root))
        try:
            shutil.rmtree(root)
            removed += count
        except FileNotFoundError:
            pass
    return removed


def leave_run(run: str) -> bool:
    """What every process calls once its node and ports are gone: when no live node of the
    run remains this process was the last, and it removes the run's files. Serialised with
    the Rust processes by an exclusive ``flock`` on the run's root (``run::leave_run``).
    Returns whether it removed them."""
    init_logging()
    gc.collect()  # drop iceoryx2 objects that only the garbage collector still holds
    domain = domain_from_env()
    cfg = iceoryx_config(run, domain)
    root = run_root(run, domain)
    try:
        fd = os.open(root, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        if not root.exists():
            return False
        live = 0
        if (root / "nodes").is_dir():
            for state in iox.Node.list(iox.ServiceType.Ipc, cfg):
                if type(state).__name__ in ("Alive", "Inaccessible"):
                    live += 1
        if live:
            return False
        remove_run_files(run)
        return True
    finally:
        os.close(fd)
