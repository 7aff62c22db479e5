"""``cheetah-jax run CONFIG [--quick] [--resume RUN_DIR]``: run an experiment described entirely by a config.

The config's ``[experiment]`` table names its ``kind``, a module of :mod:`cheetah_jax.experiments` (the
repository's ``experiments/``) with the contract stated there: ``load(raw, quick)`` and ``run(cfg, run_dir)``.
Every run gets a fresh ``results/<name>/<run-id>/`` (``<name>-quick`` for ``--quick``) holding the resolved
config and provenance (versions, git revision); an earlier run is never overwritten. ``--resume RUN_DIR``
continues an interrupted run in place, keeping its finished cells, provided the config is unchanged (keys added
since keep their defaults; a kind's report-only sections, ``REPORT_SECTIONS``, may change); with
``--report-only`` it rewrites the report from what has finished so far and runs nothing (experiment kinds with
a ``report`` function: the warm-start study).
"""

from __future__ import annotations

import argparse
import json
import shlex
from pathlib import Path

from cheetah_jax.config import ConfigError, config_to_dict, load_toml
from cheetah_jax.experiments import experiment_kinds, load_experiment
from cheetah_jax.io import new_run_dir, provenance, write_json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", type=Path, help="experiment config, e.g. configs/compare.toml")
    parser.add_argument("--quick", action="store_true", help="tiny sizes and time limits (seconds, for tests)")
    parser.add_argument("--resume", type=Path, metavar="RUN_DIR", help="continue an interrupted run in place")
    parser.add_argument("--report-only", action="store_true",
                        help="with --resume: rewrite RUN_DIR's report from what has finished, run nothing")
    parser.add_argument("--results", type=Path, default=Path("results"), help="results root (default results/)")


def _run_part(module, resolved: dict) -> dict:
    """What a resumed run must share with the one it continues: whether it is a ``--quick`` one, and the config with
    today's defaults filled in (a key added since keeps its default), less the sections only the report reads (a
    kind's ``REPORT_SECTIONS``) and, for a full run, ``[quick]`` (which only a quick run reads)."""
    quick = bool(resolved.get("quick", False))
    completed = json.loads(json.dumps(config_to_dict(module.load(resolved["config"], quick=False))))
    ignored = {*getattr(module, "REPORT_SECTIONS", ()), *(() if quick else ("quick",))}
    return {"quick": quick, **{k: v for k, v in completed.items() if k not in ignored}}


def main(args: argparse.Namespace) -> int:
    raw = load_toml(args.config)
    kind = raw.get("experiment", {}).get("kind") if isinstance(raw.get("experiment"), dict) else None
    if not isinstance(kind, str):
        raise ConfigError(f"{args.config}: [experiment] needs kind = one of {experiment_kinds()}")
    module = load_experiment(kind)
    cfg = module.load(raw, quick=args.quick)
    resolved = {"source": str(args.config), "quick": args.quick, "config": config_to_dict(cfg)}
    if args.report_only and not (args.resume and hasattr(module, "report")):
        raise ConfigError("--report-only needs --resume RUN_DIR and an experiment kind with a separate report "
                          f"(kind '{kind}' has {'one' if hasattr(module, 'report') else 'none'})")
    if args.resume:
        run_dir = args.resume
        previous = run_dir / "config.json"
        if not previous.is_file():
            raise ConfigError(f"--resume {run_dir}: not a run directory (no config.json)")
        if _run_part(module, json.loads(previous.read_text())) != _run_part(module, resolved):
            raise ConfigError(f"--resume {run_dir}: the config changed since that run; start a new run instead")
    else:
        run_dir = new_run_dir(args.results, cfg.experiment.name + ("-quick" if args.quick else ""))
        write_json(run_dir / "config.json", resolved)
    if args.report_only:
        status = module.report(cfg, run_dir)
        print(f"report: {run_dir / module.REPORT_FILE}")
        return status
    write_json(run_dir / "provenance.json", run_provenance(run_dir, resumed=bool(args.resume)))
    print(f"run directory: {run_dir}", flush=True)
    try:
        status = module.run(cfg, run_dir)
    except KeyboardInterrupt:
        again = shlex.join(["cheetah-jax", "run", str(args.config), "--resume", str(run_dir)])
        raise KeyboardInterrupt(f"resume with {again}") from None
    print(f"report: {run_dir / module.REPORT_FILE}")
    return status


def run_provenance(run_dir: Path, resumed: bool) -> dict:
    """This process's provenance; a resumed run keeps the one it started with (the revision its first cells ran
    at) and adds this one to its ``resumes``."""
    now, path = provenance(), run_dir / "provenance.json"
    if not (resumed and path.is_file()):
        return now
    first = json.loads(path.read_text())
    return first | {"resumes": [*first.get("resumes", []), now]}
