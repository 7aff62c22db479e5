"""The committed results still read: every plan file loads into a typed report, and every bound figure's data
(the committed run's metrics, the committed tightening plans) holds the series the figure draws."""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import numpy as np
import pytest

from cheetah_jax.plan import FORMAT, load_plan
from cheetah_jax.solvers.output import SolverReport

RESULTS = Path(__file__).resolve().parents[1] / "results"


def committed_plan_files() -> list[Path]:
    found = []
    for path in sorted(RESULTS.rglob("*.json")):
        data = json.loads(path.read_text())
        if isinstance(data, dict) and data.get("format") == FORMAT:
            found.append(path)
    return found


PLAN_FILES = committed_plan_files()
COMPARE_RUNS = sorted(p.parent for p in RESULTS.glob("compare/*/metrics.json"))
TIGHTENING_RUNS = sorted(p.parent for p in RESULTS.glob("tightening/*/table.json"))


def test_results_hold_plans_of_every_kind():
    assert len(PLAN_FILES) >= 70
    assert COMPARE_RUNS and TIGHTENING_RUNS


@pytest.mark.parametrize("path", PLAN_FILES, ids=lambda p: str(p.relative_to(RESULTS)))
def test_every_committed_plan_loads_with_a_typed_report_that_keeps_its_keys(path):
    raw = json.loads(path.read_text())["solver"]
    plan = load_plan(path)
    report = plan.solver
    assert isinstance(report, SolverReport) and report.name == raw["name"]
    if "verification" in raw:  # the relaxed benchmark's own plans were saved before any final check
        assert report.verification.ok == raw["verification"]["ok"]
    assert [s.to_dict() for s in report.history] == [{"scip_dual": None, **row} for row in raw.get("history", [])]
    written = report.to_dict()
    renamed = {"failure": "message"}
    always = {"name", "solve_time_s", "gap", "dual_bound"}  # written for every solve
    assert set(written) == {renamed.get(key, key) for key in raw} | always
    assert SolverReport.from_dict(written) == report


@pytest.mark.parametrize("run_dir", COMPARE_RUNS, ids=lambda p: p.name)
def test_scip_bounds_panels_of_a_committed_run_have_primal_and_dual_series(run_dir):
    compare = importlib.import_module("experiments.compare_solvers")
    cfg = compare.recorded_config(run_dir)
    cells = json.loads((run_dir / "metrics.json").read_text())["cells"]
    panels = compare.bounds_panels(cfg, cells)
    assert {panel.title for panel in panels} == {cell["task"] for cell in cells.values() if cell.get("history")}
    for panel in panels:
        series = [panel.series(label) for label, _ in panel.histories]
        # a primal curve wherever SCIP recorded an incumbent (on the stairs of 20261218T042256Z it found none)
        incumbent = any(sample.get("primal") is not None for cell in cells.values() if cell["task"] == panel.title
                        for sample in cell.get("history") or [])
        assert any(np.isfinite(primal).any() for _, primal, _ in series) == incumbent, panel.title
        assert any(np.isfinite(dual).any() for _, _, dual in series), panel.title
        assert all(np.isfinite(time_s).all() for time_s, _, _ in series), panel.title


@pytest.mark.parametrize("run_dir", TIGHTENING_RUNS, ids=lambda p: p.name)
def test_the_dual_bound_figure_of_a_committed_tightening_run_has_a_dual_series_per_task(run_dir):
    for task in {row["task"] for row in json.loads((run_dir / "table.json").read_text())}:
        duals = [sample.dual for path in run_dir.glob(f"plan-{task}-*.json")
                 for sample in load_plan(path).solver.history if sample.dual is not None]
        assert duals, task
