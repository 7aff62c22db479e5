"""A DAgger run's folder (:mod:`cheetah_jax.rl.dagger`): its files, its aggregated data and its clone.

``policy.zip`` + ``policy.pkl`` hold the best clone and its VecNormalize (loadable by SB3 and ``cheetah-jax
evaluate``), ``dagger.json`` the rounds, ``dagger.npz`` the aggregated data (the demonstration and every labelled
state, the expert's label as its action) and, with ``warm``, ``last_clone.zip`` + ``.pkl`` the clone the next round
continues. A warm start reads a run through :func:`clone_of_run` (``warmstart.dagger``, :mod:`cheetah_jax.rl.train`).
"""

from __future__ import annotations

import hashlib
import io
import json
import pickle
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

from cheetah_jax.config import ConfigError
from cheetah_jax.rl.bc import Demos, load_demos

POLICY_FILE, LOG_FILE, DATA_FILE = "policy.zip", "dagger.json", "dagger.npz"  # the policy's VecNormalize: policy.pkl
LAST_CLONE_FILE = "last_clone.zip"  # with warm: the clone the next round continues (its VecNormalize beside it)


def save_policy(path: Path, policy, write: Callable) -> None:
    """An SB3 model as ``path`` (.zip) with its VecNormalize beside it (.pkl), as ``cheetah-jax evaluate`` loads."""
    model, stats = policy
    buffer = io.BytesIO()
    model.save(buffer)
    write(path, buffer.getvalue())
    write(path.with_suffix(".pkl"), pickle.dumps(stats))


def save_data(path: Path, data: Demos, write: Callable) -> None:
    """The aggregated data as ``path`` (compressed .npz, one array per :class:`~cheetah_jax.rl.bc.Demos` field)."""
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **data._asdict())
    write(path, buffer.getvalue())


def load_data(path: Path) -> Demos:
    """A run's aggregated data (``dagger.npz``, as saved) or a demonstration file (``demo.npz``)."""
    if path.name == DATA_FILE:
        with np.load(path) as data:
            return Demos(*(data[f] for f in Demos._fields))
    return load_demos([path])


class DaggerClone(NamedTuple):
    """What a warm start takes from a DAgger run (:func:`clone_of_run`)."""

    policy_file: Path  # the run's best clone, its VecNormalize beside it
    data: Demos  # the aggregated data
    pinned: dict  # which of the run's rounds these are: best round, its data size, the files' sha256


def clone_of_run(folder: str | Path, env_name: str) -> DaggerClone:
    """A DAgger run's best clone (its ``policy.zip``, the VecNormalize ``policy.pkl`` beside it) and its aggregated
    data (``dagger.npz``: the demonstration and every labelled state, the expert's label as the action), for a warm
    start in ``env_name``; one-line errors for a folder without them or a demonstration of another env (its
    ``demo.json``, in the folder or, for a run in a subfolder, the one above; a folder without one is taken as it
    is). A run that goes on changes both files, so :func:`pinned_files` records which ones a warm start read."""
    folder = Path(folder)
    missing = [name for name in (POLICY_FILE, Path(POLICY_FILE).with_suffix(".pkl").name, DATA_FILE)
               if not (folder / name).is_file()]
    if missing:
        raise ConfigError(f"warmstart.dagger = '{folder}' has no {', '.join(missing)}: name the folder of a DAgger "
                          "run (cheetah-jax demos CONFIG --dagger writes them)")
    for meta in (folder / "demo.json", folder.parent / "demo.json"):
        if meta.is_file():
            recorded_in = json.loads(meta.read_text()).get("env", {}).get("name")
            if recorded_in not in (None, env_name):
                raise ConfigError(f"warmstart.dagger = '{folder}' copies a demonstration recorded in "
                                  f"'{recorded_in}', but run.env = '{env_name}': warm-start from a run of the same env")
            break
    data = load_data(folder / DATA_FILE)
    return DaggerClone(folder / POLICY_FILE, data, pinned_files(folder, len(data.rewards)))


def pinned_files(folder: Path, data_steps: int) -> dict:
    """The sha256 of the run's policy, normaliser and data files, the data's size, and from its ``dagger.json`` (if
    there) the round whose clone ``policy.zip`` is (the best) and the rounds finished: with the revision a warm
    start records, enough to find the very files in git's history after the run has gone on."""
    pinned = {"data_steps": data_steps, "sha256": {
        name: hashlib.sha256((folder / name).read_bytes()).hexdigest()
        for name in (POLICY_FILE, Path(POLICY_FILE).with_suffix(".pkl").name, DATA_FILE)}}
    if (folder / LOG_FILE).is_file():
        log = json.loads((folder / LOG_FILE).read_text())
        rounds = log.get("rounds", [])
        best = max(rounds, key=lambda r: r["mean_return"], default=None)
        pinned |= {"rounds_finished": len(rounds), "best_round": None if best is None else best["iteration"],
                   "best_return": None if best is None else best["mean_return"]}
    return pinned
