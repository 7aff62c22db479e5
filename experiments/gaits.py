"""Gaits across speeds: one periodic plan per speed, from a slow trot up to the fastest the model allows.

For every speed ``v`` in ``[gaits] speeds`` the plan config ``[base]`` with ``task.kind = "periodic"`` and
``task.speed = v`` (and the overrides of the ``[[gaits.band]]`` with the highest ``from_speed <= v``: faster gaits
need a shorter period and their own phases or knots) is solved (by default by the relaxed planner) through :func:`cheetah_jax.cells.solve_plan_cell`,
which certifies the plan with the verifier and draws it (``plans/v<speed>.png``, ``.gif``). The single rigid body's
own limit is ``robot.max_body_speed`` (the bound on the body's speed, and so on the average speed); speeds above it
are refused by the config, so the fastest certified row of the table is the fastest gait the planner found within
the model's limits.

Outputs in the run directory: ``plans/``, ``cells/`` (one JSON per speed, resumable), ``gaits.json`` and
``gaits.csv`` (the gait table: speed, schedule per foot, phase durations, cost, certified, solve time),
``gaits.png`` (cost and stance share against speed, the schedules as a chart) and ``README.md``. These plans are
the demonstrations' source for the learning study (:mod:`cheetah_jax.brax_bridge`).
"""

from __future__ import annotations

import csv
import dataclasses
import io
from pathlib import Path

import numpy as np

from cheetah_jax import experiments
from cheetah_jax.cells import solve_plan_cell
from cheetah_jax.config import ConfigError, apply_overrides, config_to_dict, load_section, plan_config_from_dict
from cheetah_jax.io import atomic_write_text, write_json
from cheetah_jax.robot import resolve_plan_config
from cheetah_jax.runner import Cell, run_cells

REPORT_FILE = "README.md"


@dataclasses.dataclass(frozen=True)
class ExperimentSection(experiments.ExperimentSection):  # workers: speeds planned at once
    kind: str = "gaits"
    name: str = "gaits"
    figures: bool = True  # plan figure and GIF per speed


@dataclasses.dataclass(frozen=True)
class SpeedBand:
    from_speed: float = 0.0  # m/s: the band holds for the speeds from here to the next band's from_speed
    set: tuple[str, ...] = ()  # plan overrides for those speeds (task.duration = the period, grid.phases, ...)


@dataclasses.dataclass(frozen=True)
class GaitsSection:
    speeds: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)  # m/s, one periodic plan each
    band: tuple[SpeedBand, ...] = ()  # per speed band, overrides over [base]

    def validate(self) -> None:
        if not self.speeds or any(v <= 0 for v in self.speeds) or len(set(self.speeds)) != len(self.speeds):
            raise ConfigError("gaits.speeds must be distinct speeds > 0 (m/s)")
        starts = [b.from_speed for b in self.band]
        if starts != sorted(set(starts)):
            raise ConfigError(f"gaits.band: from_speed {starts} must increase from band to band")

    def overrides(self, speed: float) -> tuple[str, ...]:
        """The overrides of the band ``speed`` falls in (none below the first band)."""
        bands = [b for b in self.band if b.from_speed <= speed]
        return bands[-1].set if bands else ()


@dataclasses.dataclass(frozen=True)
class QuickSection:
    set: tuple[str, ...] = ()  # overrides applied to every plan by --quick
    speeds: tuple[float, ...] = ()  # the speeds --quick plans (empty = all)


@dataclasses.dataclass(frozen=True)
class GaitsConfig:
    experiment: ExperimentSection = ExperimentSection()
    base: dict = dataclasses.field(default_factory=dict)
    gaits: GaitsSection = GaitsSection()
    quick: QuickSection = QuickSection()
    quick_run: bool = False


def load(raw: dict, quick: bool) -> GaitsConfig:
    cfg = load_section(GaitsConfig, raw, "config")
    if quick:
        cfg = dataclasses.replace(cfg, quick_run=True,
                                  gaits=dataclasses.replace(cfg.gaits, speeds=cfg.quick.speeds or cfg.gaits.speeds))
    build_cells(cfg)  # every speed's plan config is checked before anything runs
    return cfg


def speed_key(speed: float) -> str:
    return f"v{speed:.2f}"


def build_cells(cfg: GaitsConfig) -> list[Cell]:
    cells = []
    for speed in cfg.gaits.speeds:
        overrides = ["task.kind='periodic'", f"task.speed={speed!r}", *cfg.gaits.overrides(speed),
                     *(cfg.quick.set if cfg.quick_run else ())]
        try:
            plan_cfg = resolve_plan_config(plan_config_from_dict(apply_overrides(cfg.base, overrides)))
        except ConfigError as exc:
            raise ConfigError(f"gaits.speeds: {speed:g} m/s: {exc}") from None
        cells.append(Cell(speed_key(speed), {"task": speed_key(speed), "solver": plan_cfg.solver.name,
                                             "config": config_to_dict(plan_cfg), "start_from": None,
                                             "figures": cfg.experiment.figures}))
    return cells


def gait_rows(cfg: GaitsConfig, results: dict[str, dict], run_dir: Path) -> list[dict]:
    from cheetah_jax.plan import load_plan

    rows = []
    for speed in sorted(cfg.gaits.speeds):  # the table by speed, whatever order the cells ran in
        r = results[speed_key(speed)]
        plan = load_plan(run_dir / r["plan"])
        schedule = r.get("contact_schedule") or {}
        certified = bool(r["verified"])
        durations = np.asarray(plan.variables.durations, float) if certified else None
        grid = plan.config["grid"]
        rows.append({
            "speed": speed, "status": r["status"], "certified": certified,
            "grid": f"{grid['phases']} x {grid['knots_per_phase']}", "period_target_s": plan.config["task"]["duration"],
            "front": schedule.get("front"), "hind": schedule.get("hind"),
            "phase_durations": None if durations is None else [round(float(d), 4) for d in durations],
            "period_s": None if durations is None else round(float(durations.sum()), 4),
            "cost": r["objective"] if certified else None,
            "stance_share": None if not certified else _stance_share(plan),
            "solve_time_s": r["solve_time_s"], "compile_time_s": r["compile_time_s"], "plan": r["plan"],
        })
    return rows


def _stance_share(plan) -> float:
    """Share of the period with a foot on the ground, averaged over the two feet (per-phase contacts)."""
    durations = np.asarray(plan.variables.durations, float)
    contact = np.asarray(plan.variables.contact, float)  # (phases, 2)
    return round(float((contact.mean(axis=1) * durations).sum() / durations.sum()), 3)


def table_csv(rows: list[dict]) -> str:
    out = io.StringIO()
    fields = ["speed", "status", "certified", "grid", "period_target_s", "front", "hind", "phase_durations", "period_s",
              "cost",
              "stance_share", "solve_time_s", "compile_time_s", "plan"]
    writer = csv.DictWriter(out, fields)
    writer.writeheader()
    for row in rows:
        writer.writerow({**row, "phase_durations": " ".join(map(str, row["phase_durations"] or []))})
    return out.getvalue()


def plot_gaits(rows: list[dict], path: Path) -> Path:
    from cheetah_jax.plots import save_figure
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["certified"]]
    fig, (ax_cost, ax_gait) = plt.subplots(1, 2, figsize=(10, 3.6))
    ax_cost.plot([r["speed"] for r in ok], [r["cost"] for r in ok], "o-", label="cost")
    failed = [r["speed"] for r in rows if not r["certified"]]
    if failed:
        ax_cost.plot(failed, [0.0] * len(failed), "rx", label="no certified plan")
    ax_cost.set_xlabel("speed (m/s)")
    ax_cost.set_ylabel("cost of one period")
    ax_cost.legend()
    for r in ok:
        t = np.concatenate([[0.0], np.cumsum(r["phase_durations"])]) / r["period_s"]
        for lane, foot in enumerate(("front", "hind")):
            for phase, bit in enumerate(r[foot]):
                if bit == "1":
                    ax_gait.barh(r["speed"] + (0.1 if lane == 0 else -0.1), t[phase + 1] - t[phase], left=t[phase],
                                 height=0.18, color="C0" if lane == 0 else "C1")
    ax_gait.set_xlabel("share of the period")
    ax_gait.set_ylabel("speed (m/s)")
    ax_gait.set_title("stance: front (upper bar), hind (lower bar)")
    ax_gait.set_xlim(0, 1)
    fig.tight_layout()
    return save_figure(fig, path)


def readme(cfg: GaitsConfig, rows: list[dict]) -> str:
    lines = [f"# Gaits across speeds{' (quick)' if cfg.quick_run else ''}", "",
             "One periodic plan per speed (`task.speed`), certified by the verifier against the exact "
             "binary-contact program. Schedules per phase, `1` = stance.", "",
             "| speed (m/s) | period (s) | grid | status | certified | front | hind | phase durations (s) | cost | "
             "stance share | time (s) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        durations = " ".join(f"{d:.3f}" for d in r["phase_durations"] or []) or "-"
        lines.append(f"| {r['speed']:g} | {r['period_target_s']:g} | {r['grid']} | {r['status']} | {r['certified']} | "
                     f"{r['front'] or '-'} | "
                     f"{r['hind'] or '-'} | {durations} | {'-' if r['cost'] is None else format(r['cost'], '.4g')} | "
                     f"{'-' if r['stance_share'] is None else r['stance_share']} | {r['solve_time_s']:.3g} |")
    fastest = max((r["speed"] for r in rows if r["certified"]), default=None)
    lines += ["", f"Fastest certified gait: {'none' if fastest is None else f'{fastest:g} m/s'}.", "",
              "![gaits](gaits.png)", ""]
    return "\n".join(lines)


def run(cfg: GaitsConfig, run_dir: Path) -> int:
    cells = build_cells(cfg)
    results = run_cells(solve_plan_cell, cells, run_dir, "local", cfg.experiment.workers, describe=lambda c: c.key)
    rows = gait_rows(cfg, results, run_dir)
    write_json(run_dir / "gaits.json", {"gaits": rows})
    atomic_write_text(run_dir / "gaits.csv", table_csv(rows))
    plot_gaits(rows, run_dir / "gaits.png")
    atomic_write_text(run_dir / REPORT_FILE, readme(cfg, rows))
    return 0
