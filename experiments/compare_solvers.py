"""The comparison: relaxed plans (JAX, Ipopt) against exact mixed-integer plans (SCIP, Bonmin, enumeration).

Every task x solver cell solves one plan config (the config's ``[base]`` plus the task's and the solver's
overrides) through :func:`cheetah_jax.cells.solve_plan_cell`, which certifies the plan with the verifier. Then,
per task, the relaxed plan is read against the best certified exact plan:

    relative cost gap = (J_relaxed - J_exact*) / |J_exact*|,
    Hamming distance  = contact entries (per foot, per phase) in which the two schedules differ,
    speed-up          = t(exact solver that found J_exact*) / t_relaxed.

Outputs in the run directory: ``plans/`` (plan files, figures, GIFs), ``cells/`` (one JSON per cell),
``metrics.json``, ``summary.md`` and ``scip_bounds.png``.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, Literal

from cheetah_jax import experiments
from cheetah_jax.cells import solve_plan_cell
from cheetah_jax.compare import hamming, relative_gap
from cheetah_jax.config import ConfigError, apply_overrides, config_to_dict, load_section, plan_config_from_dict
from cheetah_jax.robot import resolve_plan_config
from cheetah_jax.io import atomic_write_text, write_json
from cheetah_jax.plots import BoundsPanel
from cheetah_jax.runner import Cell, run_cells
from cheetah_jax.solvers.output import BoundSample

REPORT_FILE = "summary.md"


@dataclasses.dataclass(frozen=True)
class ExperimentSection(experiments.ExperimentSection):
    kind: str = "compare_solvers"
    name: str = "compare"
    executor: Literal["local", "ray"] = "local"
    ray_address: str = ""  # "" starts a local Ray instance
    figures: bool = True  # plan figures and GIFs per cell


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    name: str
    set: tuple[str, ...] = ()  # overrides of [base], e.g. "task.kind='periodic'"


@dataclasses.dataclass(frozen=True)
class SolverSpec:
    label: str
    set: tuple[str, ...] = ()  # overrides, at least "solver.name='...'"
    exact: bool = False  # an exact mixed-integer solver (its certified plans compete for "best exact")
    start_from: str = ""  # label of the solver whose plan of the same task seeds this one
    max_schedules: int = 0  # skip tasks whose grid allows more contact schedules (0 = no limit): enumeration's 4^P


@dataclasses.dataclass(frozen=True)
class QuickSpec:
    set: tuple[str, ...] = ()  # overrides applied to every cell by --quick
    tasks: tuple[str, ...] = ()  # the tasks --quick keeps (empty = all)
    solvers: tuple[str, ...] = ()  # the solver labels --quick keeps (empty = all)


@dataclasses.dataclass(frozen=True)
class CompareConfig:
    experiment: ExperimentSection = ExperimentSection()
    base: dict = dataclasses.field(default_factory=dict)
    tasks: tuple[TaskSpec, ...] = ()
    solvers: tuple[SolverSpec, ...] = ()
    quick: QuickSpec = QuickSpec()
    quick_run: bool = False

    def validate(self) -> None:
        if not self.tasks or not self.solvers:
            raise ConfigError("an experiment needs at least one [[tasks]] and one [[solvers]] entry")
        labels = [s.label for s in self.solvers]
        for spec in self.solvers:
            if spec.start_from and spec.start_from not in labels:
                raise ConfigError(f"solvers '{spec.label}': start_from = '{spec.start_from}' is not a solver label")
        for names, what in ((labels, "solver label"), ([t.name for t in self.tasks], "task name")):
            if len(set(names)) != len(names):
                raise ConfigError(f"each {what} must be unique")


def _renamed_keys(raw: dict) -> dict:
    """``raw`` with keys renamed since older runs recorded their configs: a solver's ``max_phases = P`` (skip tasks of
    more than P phases, runs before 2026-12-18) is ``max_schedules = 4^P``."""
    solvers = raw.get("solvers")
    if not isinstance(solvers, list) or not any(isinstance(s, dict) and "max_phases" in s for s in solvers):
        return raw
    renamed = [{k: v for k, v in s.items() if k != "max_phases"} | {"max_schedules": 4 ** s["max_phases"]}
               if isinstance(s, dict) and "max_phases" in s else s for s in solvers]
    return {**raw, "solvers": renamed}


def load(raw: dict, quick: bool) -> CompareConfig:
    cfg = load_section(CompareConfig, _renamed_keys(raw), "config")
    if quick:
        keep_tasks, keep_solvers = set(cfg.quick.tasks), set(cfg.quick.solvers)
        unknown = (keep_tasks - {t.name for t in cfg.tasks}) | (keep_solvers - {s.label for s in cfg.solvers})
        if unknown:
            raise ConfigError(f"quick.tasks / quick.solvers name unknown entries: {sorted(unknown)}")
        cfg = dataclasses.replace(
            cfg, quick_run=True,
            tasks=tuple(t for t in cfg.tasks if not keep_tasks or t.name in keep_tasks),
            solvers=tuple(s for s in cfg.solvers if not keep_solvers or s.label in keep_solvers))
        cfg.validate()
    build_cells(cfg)  # every cell's plan config is checked before anything runs
    return cfg


def cell_key(task: str, solver: str) -> str:
    return f"{task}__{solver}"


def build_cells(cfg: CompareConfig) -> tuple[list[Cell], list[str]]:
    cells, skipped = [], []
    quick = cfg.quick.set if cfg.quick_run else ()
    for task in cfg.tasks:
        try:
            schedules = plan_config_from_dict(apply_overrides(cfg.base, [*task.set, *quick])).grid.contact_schedules
        except ConfigError as exc:
            raise ConfigError(f"task '{task.name}': {exc}") from None
        for spec in cfg.solvers:
            key = cell_key(task.name, spec.label)
            if spec.max_schedules and schedules > spec.max_schedules:
                skipped.append(key)
                continue
            try:
                plan_cfg = resolve_plan_config(plan_config_from_dict(apply_overrides(cfg.base, [*task.set, *spec.set,
                                                                                           *quick])))
            except ConfigError as exc:
                raise ConfigError(f"task '{task.name}' x solver '{spec.label}': {exc}") from None
            start = cell_key(task.name, spec.start_from) if spec.start_from else None
            cells.append(Cell(key, {"task": task.name, "solver": spec.label, "config": config_to_dict(plan_cfg),
                                    "start_from": start, "figures": cfg.experiment.figures}, depends_on=start))
    return cells, skipped


def task_comparison(cfg: CompareConfig, results: dict[str, dict], task: str) -> dict[str, Any]:
    exact_labels = [s.label for s in cfg.solvers if s.exact]
    certified = [results[k] for k in (cell_key(task, label) for label in exact_labels)
                 if k in results and results[k].get("verified")]
    best = min(certified, key=lambda r: r["objective"], default=None)
    out: dict[str, Any] = {"best_exact": None if best is None else
                           {"solver": best["solver"], "objective": best["objective"],
                            "solve_time_s": best["solve_time_s"], "gap": best["gap"]}}
    for spec in cfg.solvers:
        if spec.exact:
            continue
        r = results.get(cell_key(task, spec.label))
        if r is None:
            continue
        ok = bool(r.get("verified")) and best is not None
        out[spec.label] = {
            "verified": r.get("verified"),
            "relative_cost_gap": relative_gap(r["objective"], best["objective"]) if ok else None,
            "hamming": hamming(r.get("contact_schedule"), best.get("contact_schedule")) if ok else None,
            "speedup": (best["solve_time_s"] / r["solve_time_s"]) if ok and r.get("solve_time_s") else None,
        }
    return out


def stance_pairs(cfg: CompareConfig) -> list[tuple[str, str]]:
    """(velocity task, position task) names: tasks whose overrides are another's plus the position form."""
    position = "program.stance='position'"
    by_overrides = {tuple(task.set): task.name for task in cfg.tasks}
    return [(by_overrides[tuple(x for x in task.set if x != position)], task.name) for task in cfg.tasks
            if position in task.set and tuple(x for x in task.set if x != position) in by_overrides]


def _fmt(value, spec=".4g") -> str:
    if value is None:
        return "-"
    return format(value, spec) if isinstance(value, (int, float)) and not isinstance(value, bool) else str(value)


def summary_markdown(cfg: CompareConfig, results: dict[str, dict], comparisons: dict, skipped: list[str]) -> str:
    lines = [f"# {cfg.experiment.name}{' (quick)' if cfg.quick_run else ''}", "",
             "Every plan is re-checked by the verifier against the exact binary-contact program; `verified` is its "
             "verdict, not the solver's.", "",
             "Time is the solver's wall time in its own process; for the JAX planner it includes the compilation, "
             "shown separately.", "",
             "`variables` and `rows` are the program's size (a stance form's, a terrain's) as every solver receives "
             "it.", "",
             "| task | solver | status | verified | objective | max violation | time (s) | compile (s) | gap | front "
             "| hind | variables | rows |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for task in cfg.tasks:
        for spec in cfg.solvers:
            key = cell_key(task.name, spec.label)
            if key in skipped:
                lines.append(f"| {task.name} | {spec.label} | skipped (more than {spec.max_schedules} contact schedules) |"
                             " | | | | | | | | | |")
                continue
            r = results.get(key)
            if r is None:
                continue
            sched, size = r.get("contact_schedule") or {}, r.get("program") or {}
            lines.append(f"| {task.name} | {spec.label} | {r['status']} | {_fmt(r.get('verified'))} | "
                         f"{_fmt(r.get('objective'))} | {_fmt(r.get('max_violation'), '.1e')} | "
                         f"{_fmt(r.get('solve_time_s'), '.3g')} | {_fmt(r.get('compile_time_s'), '.3g')} | "
                         f"{_fmt(r.get('gap'), '.2%')} | "
                         f"{sched.get('front', '-')} | {sched.get('hind', '-')} | "
                         f"{_fmt(size.get('variables'))} | {_fmt(size.get('rows'))} |")
    relaxed = [s.label for s in cfg.solvers if not s.exact]
    lines += ["", "## Relaxed against the best certified exact plan", "",
              "| task | best exact | exact cost | " + " | ".join(f"{l}: cost gap, Hamming, speed-up" for l in relaxed)
              + " |", "|---|---|---|" + "---|" * len(relaxed)]
    for task in cfg.tasks:
        c = comparisons[task.name]
        best = c["best_exact"] or {}
        cols = []
        for label in relaxed:
            entry = c.get(label) or {}
            cols.append(f"{_fmt(entry.get('relative_cost_gap'), '+.2%')}, {_fmt(entry.get('hamming'))}, "
                        f"{_fmt(entry.get('speedup'), '.3g')}x")
        lines.append(f"| {task.name} | {best.get('solver', 'none certified')} | {_fmt(best.get('objective'))} | "
                     + " | ".join(cols) + " |")
    pairs = stance_pairs(cfg)
    if pairs:
        lines += ["", "## Stance forms side by side", "",
                  "The same task with foot velocities (`velocity`) and without (`position`): program size, the "
                  "solver's time (s) and the certified cost (`-` when not certified).", "",
                  "| task | solver | velocity: variables, rows | position: variables, rows | velocity: time, cost "
                  "| position: time, cost |", "|---|---|---|---|---|---|"]
        for velocity, position in pairs:
            for spec in cfg.solvers:
                forms = [results.get(cell_key(task, spec.label)) or {} for task in (velocity, position)]
                sizes = [f"{_fmt((r.get('program') or {}).get('variables'))}, "
                         f"{_fmt((r.get('program') or {}).get('rows'))}" for r in forms]
                runs = [f"{_fmt(r.get('solve_time_s'), '.3g')}, "
                        f"{_fmt(r.get('objective') if r.get('verified') else None)}" for r in forms]
                lines.append(f"| {velocity} | {spec.label} | " + " | ".join(sizes + runs) + " |")
    errors = [r for r in results.values() if r.get("error")]
    if errors:
        lines += ["", "## Errors", ""] + [f"- {r['key']}: {r['error']}" for r in errors]
    return "\n".join(lines) + "\n"


def bounds_panels(cfg: CompareConfig, results: dict[str, dict]) -> list[BoundsPanel]:
    """Per task with a bound history: every solver's history (by label) and the verified relaxed plans."""
    panels = []
    for task in cfg.tasks:
        histories = tuple((s.label, tuple(BoundSample.from_dict(row) for row in results[k]["history"]))
                          for s in cfg.solvers for k in [cell_key(task.name, s.label)]
                          if k in results and results[k].get("history"))
        if not histories:
            continue
        marks = tuple((s.label, results[k].get("solve_time_s"), results[k].get("objective"))
                      for s in cfg.solvers if not s.exact
                      for k in [cell_key(task.name, s.label)] if k in results and results[k].get("verified"))
        panels.append(BoundsPanel(task.name, histories, marks))
    return panels


def recorded_config(run_dir: Path) -> CompareConfig:
    """The config a run recorded in its ``config.json``, keys renamed since in their new form."""
    return load_section(CompareConfig, _renamed_keys(json.loads((run_dir / "config.json").read_text())["config"]),
                        "config")


def replot_bounds(run_dir: Path) -> Path | None:
    """Redraw ``scip_bounds.png`` of a finished run from its ``config.json`` and ``metrics.json`` alone."""
    from cheetah_jax.plots import plot_bounds

    cfg = recorded_config(run_dir)
    panels = bounds_panels(cfg, json.loads((run_dir / "metrics.json").read_text())["cells"])
    return plot_bounds(panels, run_dir / "scip_bounds.png") if panels else None


def run(cfg: CompareConfig, run_dir: Path) -> int:
    cells, skipped = build_cells(cfg)
    results = run_cells(solve_plan_cell, cells, run_dir, cfg.experiment.executor, cfg.experiment.workers,
                        cfg.experiment.ray_address, describe=lambda c: c.key)
    comparisons = {task.name: task_comparison(cfg, results, task.name) for task in cfg.tasks}
    write_json(run_dir / "metrics.json", {"cells": results, "tasks": comparisons, "skipped": skipped})
    atomic_write_text(run_dir / "summary.md", summary_markdown(cfg, results, comparisons, skipped))
    panels = bounds_panels(cfg, results)
    if panels:
        from cheetah_jax.plots import plot_bounds

        plot_bounds(panels, run_dir / "scip_bounds.png")
    return 0
