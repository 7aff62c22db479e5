"""Atomic file writes, run directories, provenance (versions, git revision) and silenced C-level output."""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import logging
import os
import platform
import subprocess
import sys
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any

_TRACKED_PACKAGES = (
    "cheetah-jax", "jax", "jaxlib", "numpy", "scipy", "brax", "mujoco", "gymnasium",
    "stable-baselines3", "torch", "pyscipopt", "casadi", "matplotlib",
)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` so that readers see either the old file or the whole new one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o644)  # mkstemp's 0600 would make results unreadable to other users
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=2, default=_json_default) + "\n")


def _json_default(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def git_revision(cwd: str | os.PathLike | None = None) -> str | None:
    """The current commit (with ``-dirty`` when the tree has uncommitted changes), or None outside git."""
    cwd = cwd or Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd,
                               capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return rev.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def package_versions() -> dict[str, str | None]:
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in _TRACKED_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def provenance() -> dict[str, Any]:
    """What a result needs to be reproduced: package versions, git revision, time and host."""
    return {
        "versions": package_versions(),
        "git_revision": git_revision(),
        "time_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "host": platform.node(),
        "cpu_count": os.cpu_count(),
    }


def new_run_dir(root: str | os.PathLike, experiment: str) -> Path:
    """A fresh ``root/experiment/<UTC time>[-n]/``; an earlier run is never reused or overwritten."""
    base = Path(root) / experiment
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    for suffix in range(1000):
        run_dir = base / (stamp if suffix == 0 else f"{stamp}-{suffix}")
        try:
            run_dir.mkdir(parents=True, exist_ok=False)
            return run_dir
        except FileExistsError:
            continue
    raise RuntimeError(f"could not create a new run directory under {base}")


def new_recorded_run(root: str | os.PathLike, experiment: str, config: dict[str, Any]) -> Path:
    """A :func:`new_run_dir` holding ``config.json`` (``config`` and the load average at the start) and
    ``provenance.json``: what a benchmark's results need beside them."""
    run_dir = new_run_dir(root, experiment)
    write_json(run_dir / "config.json", config | {"load_average_start": os.getloadavg()})
    write_json(run_dir / "provenance.json", provenance())
    return run_dir


@contextlib.contextmanager
def silence_fd(fd: int, enabled: bool = True):
    """Send file descriptor ``fd`` (1 stdout, 2 stderr) to the null device for the block, C libraries included.

    Python's ``sys.stdout``/``sys.stderr`` are flushed first so that nothing written before the block is lost;
    with ``enabled`` false the block runs unchanged.
    """
    if not enabled:
        yield
        return
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(fd)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


def log_progress(level: int = logging.INFO) -> None:
    """Print the ``cheetah_jax`` loggers' progress lines (compiles, resumes, evaluations) on stderr, time-stamped."""
    logging.basicConfig(format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    logging.getLogger("cheetah_jax").setLevel(level)
