"""Experiment kinds, installed as :mod:`cheetah_jax.experiments` (the repository's ``experiments/`` folder).

An experiment config names its kind in ``[experiment] kind = "<module>"``; every kind is a module here with
one contract:

* ``load(raw: dict, quick: bool) -> config``: the typed config, validated (a :class:`~cheetah_jax.config.ConfigError`
  names a bad key); ``quick`` shrinks sizes and limits to seconds (for tests and first runs); the config has an
  ``experiment.name`` (its results go to ``results/<name>/<run-id>/``);
* ``run(cfg, run_dir: Path) -> int``: does the work into ``run_dir``, resumable (finished parts are kept), writes
  its report ``run_dir/<REPORT_FILE>`` (a module constant), returns an exit status;
* optionally ``report(cfg, run_dir) -> int``: rewrites the report from what has finished, running nothing
  (``cheetah-jax run CONFIG --resume RUN_DIR --report-only``; for studies too long to wait for).

``cheetah-jax run CONFIG`` (:mod:`cheetah_jax.cli.run`) finds the kind through :func:`load_experiment`, so it works
from an installed package as from a checkout.
"""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
from types import ModuleType

from cheetah_jax.config import ConfigError


def experiment_kinds() -> list[str]:
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))


def load_experiment(kind: str) -> ModuleType:
    """The module of experiment ``kind``; a :class:`ConfigError` lists the known kinds."""
    if kind not in experiment_kinds():
        raise ConfigError(f"experiment.kind = '{kind}' is unknown: known kinds are {experiment_kinds()}")
    return importlib.import_module(f"{__name__}.{kind}")



@dataclasses.dataclass(frozen=True)
class ExperimentSection:
    """``[experiment]``, common to every kind (each kind's subclass names itself and adds its own keys)."""

    kind: str = ""
    name: str = ""  # results/<name>/<run-id>/
    workers: int = 1  # cells run at once (timings are cleanest with 1)

    def validate(self) -> None:
        if self.workers < 1:
            raise ConfigError(f"experiment.workers = {self.workers} must be >= 1")
