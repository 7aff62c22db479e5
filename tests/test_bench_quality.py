"""The quality part of benchmarks/relaxed.py: its per-grid shares, its reuse of a finished run's enumeration and
its account of how the search met the best schedule (pure functions, no solve)."""

import importlib.util
import json

from conftest import ROOT

spec = importlib.util.spec_from_file_location("bench_relaxed", ROOT / "benchmarks" / "relaxed.py")
bench = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bench)


def row(ratio, grid="4x6", **extra):
    return {"grid": grid, "ratio": ratio, "relaxed_cost": None if ratio is None else ratio,
            "one_flip_optimal": ratio is not None, "solves": 10, "ratio_without_restarts": ratio} | extra


def test_the_summary_counts_within_1_percent_above_5_percent_and_certified_per_grid():
    rows = [row(1.0, ratio_without_restarts=1.2, solves=20), row(1.009), row(1.02), row(1.06), row(None),
            row(1.0, grid="4x10")]
    small, large = bench.quality_summary(rows)
    assert (small["grid"], small["tasks"], small["certified"], small["compared"]) == ("4x6", 5, 4, 4)
    assert (small["within_1pct_without_restarts"], small["mean_solves"]) == (1, 12.0)
    assert (small["within_1pct"], small["above_5pct"], small["worst_ratio"]) == (2, 1, 1.06)
    assert (large["grid"], large["tasks"], large["within_1pct"], large["above_5pct"]) == ("4x10", 1, 1, 0)


def test_a_finished_runs_enumeration_is_found_by_task(tmp_path):
    task = {"grid": "4x6", "kind": "slope", "distance": 0.3, "duration": 1.0, "speed": 1.0, "slope_deg": -4.0}
    path = tmp_path / "quality.json"
    path.write_text(json.dumps({"per_task": [task | {"enumeration_cost": 0.5}]}))
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"per_task": [task | {"slope_deg": 4.0, "enumeration_cost": 0.7}]}))
    found = bench.reference_rows([str(path), str(other)])
    assert found[tuple(task[k] for k in bench.TASK_KEYS)]["enumeration_cost"] == 0.5
    assert found[tuple((task | {"slope_deg": 4.0})[k] for k in bench.TASK_KEYS)]["enumeration_cost"] == 0.7
    assert bench.reference_rows([]) == {}


def test_the_diagnosis_says_whether_the_best_was_solved_and_names_the_cheapest_certified_neighbour():
    result = {"enumeration_schedule": "D..D", "relaxed_schedule": "D.DD", "relaxed_cost": 1.0,
              "enumeration_costs": {"D..D": 0.8, "DFDD": 0.95, "D.DD": 1.0, "D.FD": 0.9}}  # D..D: two flips away
    report = {"schedules": [{"schedule": "D..D", "status": "max_iterations", "objective": 2.0, "verified": False,
                             "iterations": 150, "move": "one-flip"}]}
    found = bench.search_diagnosis(result, report)
    assert found["best_tried"] and found["best_as_solved"]["status"] == "max_iterations"
    assert found["cheapest_neighbour"] == "D.FD" and found["cheapest_neighbour_ratio"] == 0.9
    assert not bench.search_diagnosis(result, {"schedules": []})["best_tried"]


def test_the_restart_account_separates_the_search_before_its_restarts():
    rows = [{"schedule": "D..D", "restart": 0, "verified": True, "objective": 1.2, "iterations": 30},
            {"schedule": "D.D.", "restart": 0, "verified": False, "objective": 0.5, "iterations": 20},
            {"schedule": "DD.D", "restart": 2, "verified": True, "objective": 1.0, "iterations": 25}]
    found = bench.restart_account({"schedules": [r | {"status": "converged"} for r in rows],
                                   "best_schedule": "DD.D"}, 1.0)
    assert (found["main_search_cost"], found["ratio_without_restarts"]) == (1.2, 1.2)
    assert (found["restart_solves"], found["returned_by_restart"], found["search_iterations"]) == (1, 2, 75)
