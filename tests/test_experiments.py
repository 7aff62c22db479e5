"""The experiment kinds: the solver comparison end to end on its quick variant (narrowed to one task), the
warm-start study and the gait table through their configs, and the config checks."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path

import pytest

from cheetah_jax.cli import main as cli_main
from cheetah_jax.config import ConfigError
from cheetah_jax.experiments import load_experiment
from cheetah_jax.io import new_run_dir
from conftest import CONFIGS

compare = load_experiment("compare_solvers")


def raw_compare() -> dict:
    return tomllib.loads((CONFIGS / "compare.toml").read_text())


def test_the_full_config_names_the_whole_suite():
    cfg = compare.load(raw_compare(), quick=False)
    tasks = {t.name for t in cfg.tasks}
    assert {"translate_short", "translate_long", "periodic_slow", "periodic_medium", "periodic_fast", "slope_up",
            "slope_down", "gap", "step", "stairs", "translate_long_position", "gap_position"} <= tasks
    labels = {s.label for s in cfg.solvers}
    assert {"relaxed", "ipopt_relaxed", "scip", "scip_from_relaxed", "bonmin", "enumerate"} <= labels
    cells, skipped = compare.build_cells(cfg)
    assert len(cells) + len(skipped) == len(tasks) * len(labels)
    seeded = [c for c in cells if c.payload["solver"] == "scip_from_relaxed"]
    assert all(c.depends_on.endswith("__relaxed") for c in seeded)


def test_the_scaling_comparison_enumerates_only_where_the_schedules_are_few():
    cfg = compare.load(tomllib.loads((CONFIGS / "compare_scaling.toml").read_text()), quick=False)
    cells, skipped = compare.build_cells(cfg)
    assert skipped == ["phases_8__enumerate_jax", "per_knot_4__enumerate_jax"]  # 65,536 and 4^25 > 4,096
    grids = {c.payload["task"]: c.payload["config"]["grid"] for c in cells if c.payload["solver"] == "scip"}
    assert [grids[t]["phases"] for t in ("phases_4", "phases_6", "phases_8", "per_knot_4")] == [4, 6, 8, 4]
    assert grids["per_knot_4"]["contact_per"] == "knot"
    comparisons = {task.name: compare.task_comparison(cfg, {}, task.name) for task in cfg.tasks}
    summary = compare.summary_markdown(cfg, {}, comparisons, skipped)
    assert "| phases_8 | enumerate_jax | skipped (more than 4096 contact schedules) |" in summary


def test_the_stance_forms_of_a_task_are_reported_side_by_side():
    cfg = compare.load(raw_compare(), quick=False)
    assert compare.stance_pairs(cfg) == [("translate_long", "translate_long_position"), ("gap", "gap_position")]
    cell = {"solver": "scip", "verified": True, "solve_time_s": 2.0, "objective": 1.5, "status": "feasible",
            "gap": 0.0}
    results = {compare.cell_key("gap", "scip"): cell | {"program": {"variables": 987, "rows": 2345}},
               compare.cell_key("gap_position", "scip"): cell | {"program": {"variables": 823, "rows": 2177}}}
    comparisons = {task.name: compare.task_comparison(cfg, results, task.name) for task in cfg.tasks}
    summary = compare.summary_markdown(cfg, results, comparisons, [])
    assert "| gap | scip | 987, 2345 | 823, 2177 | 2, 1.5 | 2, 1.5 |" in summary.split("## Stance forms")[1]


def test_bad_experiment_configs_name_the_culprit():
    raw = raw_compare()
    raw["tasks"][0]["set"] = ["task.distanse=0.3"]
    with pytest.raises(ConfigError, match="task 'translate_short': unknown key 'task.distanse'"):
        compare.load(raw, quick=False)
    raw = raw_compare()
    raw["solvers"][3]["start_from"] = "nobody"
    with pytest.raises(ConfigError, match="start_from = 'nobody'"):
        compare.load(raw, quick=False)
    raw = raw_compare()
    raw["experiment"]["wrokers"] = 2
    with pytest.raises(ConfigError, match="unknown key 'experiment.wrokers'"):
        compare.load(raw, quick=False)


def test_run_verb_rejects_an_unknown_experiment_kind(tmp_path, capsys):
    config = tmp_path / "x.toml"
    config.write_text('[experiment]\nkind = "no_such_experiment"\n')
    assert cli_main(["run", str(config)]) == 2
    err = capsys.readouterr().err
    assert "experiment.kind = 'no_such_experiment' is unknown" in err and "compare_solvers" in err and "warmstart" in err


def test_report_only_needs_a_run_dir_and_a_kind_with_a_report(tmp_path, capsys):
    assert cli_main(["run", str(CONFIGS / "warmstart.toml"), "--report-only"]) == 2
    assert "--report-only needs --resume RUN_DIR" in capsys.readouterr().err
    assert cli_main(["run", str(CONFIGS / "compare.toml"), "--resume", str(tmp_path), "--report-only"]) == 2
    assert "kind 'compare_solvers' has none" in capsys.readouterr().err


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    raw = raw_compare()
    # the quick set's node limit ends the branch-and-bound; this time limit only a hang reaches
    raw["quick"]["set"] += ["solver.time_limit=600.0"]
    cfg = compare.load(raw, quick=True)
    keep = {"relaxed", "scip", "scip_from_relaxed", "enumerate"}
    cfg = dataclasses.replace(
        cfg, tasks=cfg.tasks[:1], solvers=tuple(s for s in cfg.solvers if s.label in keep),
        experiment=dataclasses.replace(cfg.experiment, workers=2))
    run_dir = new_run_dir(tmp_path_factory.mktemp("results"), "compare-quick")
    assert compare.run(cfg, run_dir) == 0
    return cfg, run_dir


def test_quick_comparison_writes_certified_plans_metrics_and_report(quick_run):
    cfg, run_dir = quick_run
    metrics = json.loads((run_dir / "metrics.json").read_text())
    cells = metrics["cells"]
    assert set(cells) == {f"translate_short__{s.label}" for s in cfg.solvers}
    for key, cell in cells.items():
        for field in ("status", "objective", "max_violation", "solve_time_s", "gap", "contact_schedule", "program"):
            assert field in cell, (key, field)
        plan_file = run_dir / cell["plan"]
        assert plan_file.is_file()
        if cell["status"] in ("optimal", "feasible", "time_limit"):
            assert cell["verified"] and cell["max_violation"] <= 1e-5
            assert cli_main(["verify", str(plan_file)]) == 0
    assert cells["translate_short__relaxed"]["verified"], cells["translate_short__relaxed"]
    comparison = metrics["tasks"]["translate_short"]
    assert comparison["best_exact"] is not None
    relaxed = comparison["relaxed"]
    assert relaxed["relative_cost_gap"] is not None and relaxed["hamming"] is not None
    summary = (run_dir / "summary.md").read_text()
    assert "Relaxed against the best certified exact plan" in summary
    assert (run_dir / "plans" / "translate_short__relaxed.png").is_file()
    assert (run_dir / "plans" / "translate_short__relaxed.gif").is_file()


def test_rerunning_a_finished_run_keeps_every_cell(quick_run):
    cfg, run_dir = quick_run
    before = {p.name: p.stat().st_mtime_ns for p in (run_dir / "cells").glob("*.json")}
    assert compare.run(cfg, run_dir) == 0
    after = {p.name: p.stat().st_mtime_ns for p in (run_dir / "cells").glob("*.json")}
    assert before == after


def test_the_warmstart_study_is_an_experiment_kind_with_a_quick_variant():
    study = load_experiment("warmstart")
    raw = tomllib.loads((CONFIGS / "warmstart.toml").read_text())
    full = study.load(raw, quick=False)
    run_dir = Path("results/warmstart/20261215T000000Z")  # only named: train_configs creates nothing
    runs = study.train_configs(full, run_dir)
    assert {(c.run.algo, c.condition) for c in runs} == {(a, c) for a, warm in (("ppo", "dapg"), ("sac", "rlpd"))
                                                         for c in ("scratch", "clone", warm)}
    assert len(runs) == 30 and all(c.run_dir.parent == run_dir / "runs" for c in runs)
    assert [c.run.seed for c in runs[:6]] == [0] * 6  # seed by seed: an unfinished study has whole seeds
    assert {c.run.env for c in runs} == {"halfcheetah_v5"}
    quick = study.train_configs(study.load(raw, quick=True), run_dir)
    assert len(quick) == 6 and all(c.run.total_timesteps == 2000 and c.run.seed == 0 for c in quick)
    development = tomllib.loads((CONFIGS / "warmstart_dev_sac_dagger.toml").read_text())  # no [quick] of its own
    assert "quick" not in development
    (tiny,) = study.train_configs(study.load(development, quick=True), run_dir)
    assert (tiny.run.total_timesteps, tiny.warmstart.warmup.steps, tiny.warmstart.bc.epochs) == (2000, 1000, 1)
    raw["studies"][0]["set"] = ["run.num_envz=2"]
    with pytest.raises(ConfigError, match="studies 'configs/train_ppo.toml' .*unknown key 'run.num_envz'"):
        study.load(raw, quick=False)


def test_the_gait_table_is_an_experiment_kind_with_one_periodic_plan_per_speed():
    gaits = load_experiment("gaits")
    raw = tomllib.loads((CONFIGS / "gaits.toml").read_text())
    full = gaits.load(raw, quick=False)
    cells = gaits.build_cells(full)
    assert [c.key for c in cells] == [gaits.speed_key(v) for v in full.gaits.speeds]
    assert all(c.payload["config"]["task"]["kind"] == "periodic" for c in cells)
    period = {c.payload["config"]["task"]["speed"]: c.payload["config"]["task"]["duration"] for c in cells}
    assert (period[4.0], period[4.5], period[6.0], period[10.0]) == (0.6, 0.4, 0.3, 0.3)  # each speed its band's
    base = cells[0].payload["config"]  # the Brax-facing robot, with feet that lift
    assert base["robot"]["limits"] == "mjcf" and base["program"]["swing_clearance"] > 0
    quick = gaits.build_cells(gaits.load(raw, quick=True))
    assert len(quick) == 2 and quick[0].payload["config"]["grid"]["knots_per_phase"] == 3
    raw["gaits"]["speeds"] = [1.0, 11.0]
    with pytest.raises(ConfigError, match="gaits.speeds: 11 m/s: .*max_body_speed = 10"):
        gaits.load(raw, quick=False)
    raw["gaits"]["speeds"] = [1.0, 1.0]
    with pytest.raises(ConfigError, match="gaits.speeds must be distinct"):
        gaits.load(raw, quick=False)


def test_a_resumed_study_may_change_its_report_and_lacks_keys_added_since_but_not_its_runs(tmp_path, capsys):
    from cheetah_jax.config import config_to_dict

    study = load_experiment("warmstart")
    text = (CONFIGS / "warmstart.toml").read_text()
    saved = config_to_dict(study.load(tomllib.loads(text), quick=False))
    del saved["report"]["scratch_from"]  # a run directory made before the key existed
    saved["quick"]["set"] = []  # and before --quick had budgets of its own: a full run reads no [quick]
    (tmp_path / "config.json").write_text(json.dumps({"source": "configs/my_study.toml", "quick": False,
                                                      "config": saved}))
    other_report = tmp_path / "report.toml"
    other_report.write_text(text.replace("[report]\nepisodes = 10", "[report]\nepisodes = 3"))
    assert cli_main(["run", str(other_report), "--resume", str(tmp_path), "--report-only"]) == 0
    assert "Generated by `cheetah-jax run configs/my_study.toml`" in (tmp_path / "README.md").read_text()
    other_seeds = tmp_path / "seeds.toml"
    other_seeds.write_text(text.replace("seeds = [0, 1, 2, 3, 4]", "seeds = [0]", 1))
    assert cli_main(["run", str(other_seeds), "--resume", str(tmp_path), "--report-only"]) == 2
    assert "the config changed since that run" in capsys.readouterr().err
