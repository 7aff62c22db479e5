"""The cell runner: results kept on resume, crashes recorded, dependencies respected, local and Ray executors."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from cheetah_jax.io import new_run_dir
from cheetah_jax.runner import Cell, finished_cells, run_cells


def square_cell(run_dir: Path, cell: Cell) -> dict:
    """A cheap cell: squares its number, fails on request, and leaves a trace of every execution."""
    trace = run_dir / "trace" / f"{cell.key}-{time.time_ns()}"
    trace.parent.mkdir(parents=True, exist_ok=True)
    trace.write_text("ran")
    if cell.payload.get("fail"):
        raise RuntimeError("planted failure")
    upstream = None
    if cell.depends_on:
        upstream = json.loads((run_dir / "cells" / f"{cell.depends_on}.json").read_text())["value"]
    return {"status": "ok", "value": cell.payload["x"] ** 2, "upstream": upstream}


def cells() -> list[Cell]:
    return [Cell("a", {"x": 2}), Cell("b", {"x": 3}, depends_on="a"), Cell("c", {"x": 4, "fail": True})]


def executions(run_dir: Path) -> int:
    return len(list((run_dir / "trace").glob("*")))


def test_local_run_records_results_and_failures_and_resume_skips_finished_cells(tmp_path):
    run_dir = new_run_dir(tmp_path, "demo")
    results = run_cells(square_cell, cells(), run_dir, "local", workers=2)
    assert results["a"]["value"] == 4
    assert results["b"]["upstream"] == 4  # ran after its dependency
    assert results["c"]["status"] == "error" and "planted failure" in results["c"]["error"]
    assert set(finished_cells(run_dir)) == {"a", "b", "c"}
    assert executions(run_dir) == 3
    (run_dir / "cells" / "b.json").unlink()  # as if the run had been interrupted before b finished
    again = run_cells(square_cell, cells(), run_dir, "local", workers=1)
    assert executions(run_dir) == 4  # only b ran again
    assert again["b"]["value"] == 9 and again["a"] == results["a"]


def test_new_run_directories_never_reuse_an_earlier_one(tmp_path):
    first, second = new_run_dir(tmp_path, "x"), new_run_dir(tmp_path, "x")
    assert first != second and first.is_dir() and second.is_dir()


def test_ray_executor_runs_the_same_cells(tmp_path):
    pytest.importorskip("ray")
    run_dir = new_run_dir(tmp_path, "ray")
    results = run_cells(square_cell, cells()[:2], run_dir, "ray", workers=2)
    assert results["a"]["value"] == 4 and results["b"]["upstream"] == 4
