"""Fixed-contact NLPs by the JAX interior point agree with Ipopt on the tiny grid, and certify (x64)."""

import dataclasses
import time

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from cheetah_jax import program  # noqa: E402
from cheetah_jax.config import load_plan_config  # noqa: E402
from cheetah_jax.optim.solution import OptimStatus  # noqa: E402
from cheetah_jax.robot import resolve_plan_config  # noqa: E402
from cheetah_jax.relaxed.second_order import fixed_contact as fc  # noqa: E402

from conftest import CONFIGS, make_config  # noqa: E402

SEQUENCES = ("DD", "DH", "FF")  # two feasible schedules (Ipopt: 0.268232, 0.267745) and one Ipopt calls infeasible


@pytest.fixture(scope="module")
def tiny():
    cfg = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml"))
    problem = program.Problem.from_config(cfg)
    return cfg, problem, fc.fixed_contact_program(problem)


def test_tiny_grid_agrees_with_ipopt_and_certifies(tiny):
    """Three schedules, each against Ipopt from the same guess, through the one-schedule program that
    ``fixed_schedule`` compiles too (the batched program is checked by the enumeration below)."""
    from cheetah_jax.solvers import nlp

    cfg, problem, fcp = tiny
    schedules = [program.parse_sequence(s) for s in SEQUENCES]
    solved = [(result, i) for _, result, i in fc.solve_until(fcp, problem, schedules, np.inf, chunk=1).rows()]
    status = [OptimStatus(int(result.status[i])) for result, i in solved]
    checks = [fc.certify(problem, result)[i] for result, i in solved]
    casadi_nlp = nlp.build_nlp(problem)
    solver = nlp.ipopt(casadi_nlp)
    bounds = program.variable_bounds(problem)
    ipopt = [nlp.solve_fixed_contacts(solver, casadi_nlp, problem, bounds, s) for s in schedules]
    for k in range(2):  # feasible: Ipopt's cost or lower, certified, in a comparable number of iterations
        result, i = solved[k]
        assert ipopt[k].success
        assert status[k] is OptimStatus.CONVERGED
        assert checks[k].ok, checks[k].summary()
        assert result.cost[i] <= ipopt[k].objective * (1 + 1e-4)
        assert result.iterations[i] <= 2 * ipopt[k].iterations
        lower, upper = fc.schedule_bounds(fcp, problem, schedules[k])  # the pinned-row bounds keep Ipopt's optimum
        x = fcp.to_x(ipopt[k].variables)
        assert np.all(x >= lower - 1e-6) and np.all(x <= upper + 1e-6)
    assert not ipopt[2].success  # infeasible: a clear status, never certified
    assert status[2] is OptimStatus.INFEASIBLE
    assert not checks[2].ok


def test_one_compiled_solver_serves_every_iteration_limit_and_keeps_each(tiny):
    _, problem, fcp = tiny
    short = fc.FIXED_CONTACT_OPTIONS._replace(max_iter=3)
    compiled, _ = fc.compiled_batch_solver(fcp, 1, fc.FIXED_CONTACT_OPTIONS)
    again, seconds = fc.compiled_batch_solver(fcp, 1, short)
    assert again is compiled and seconds == 0.0  # the limit is an argument, not part of the program
    schedule = [program.parse_sequence("DD")]
    cut = fc.solve_schedules(fcp, problem, schedule, compiled, short)
    full = fc.solve_schedules(fcp, problem, schedule, compiled, fc.FIXED_CONTACT_OPTIONS)
    assert int(cut.iterations[0]) == 3 and OptimStatus(int(cut.status[0])) is OptimStatus.MAX_ITERATIONS
    assert int(full.iterations[0]) > 3 and OptimStatus(int(full.status[0])) is OptimStatus.CONVERGED


def test_a_stall_window_stops_an_infeasible_schedule_early_and_leaves_a_feasible_one_alone(tiny):
    """HF cannot meet the tiny task (its violation stalls near 0.1-1); DD converges in under two windows' worth."""
    _, problem, fcp = tiny
    compiled, _ = fc.compiled_batch_solver(fcp, 1, fc.FIXED_CONTACT_OPTIONS)
    watched = fc.FIXED_CONTACT_OPTIONS._replace(stall_window=10)
    again, seconds = fc.compiled_batch_solver(fcp, 1, watched)
    assert again is compiled and seconds == 0.0  # the window is an argument, not part of the program
    for label, expected in (("HF", OptimStatus.LOCALLY_INFEASIBLE), ("DD", OptimStatus.CONVERGED)):
        schedule = [program.parse_sequence(label)]
        off = fc.solve_schedules(fcp, problem, schedule, compiled)
        on = fc.solve_schedules(fcp, problem, schedule, compiled, watched)
        assert OptimStatus(int(on.status[0])) is expected, label
        if expected is OptimStatus.CONVERGED:
            assert int(on.iterations[0]) == int(off.iterations[0]) and on.cost[0] == off.cost[0]
        else:
            assert OptimStatus(int(off.status[0])) is not OptimStatus.CONVERGED
            assert int(on.iterations[0]) < int(off.iterations[0]) and on.violation[0] > 1e-3


def test_round_trip_of_the_stage_order(tiny):
    _, problem, fcp = tiny
    schedule = program.parse_sequence("DH")
    guess = program.initial_guess(problem, schedule)
    back = fcp.to_variables(fcp.to_x(guess), schedule)
    for part, expected in zip(back, guess):
        np.testing.assert_array_equal(part, expected)


def test_periodic_task_carries_its_first_knot_as_globals():
    problem = program.Problem.from_config(make_config(task="periodic", phases=2, knots=2))
    fcp = fc.fixed_contact_program(problem)
    structure = fcp.nlp.structure
    assert structure.n_stages == problem.n_knots - 1
    assert structure.n_globals == structure.stage_size + problem.n_phases


@pytest.fixture(scope="module")
def enumerations():
    """The tiny grid's 16 sequences enumerated by both backends (JAX in batches of 8: two compiled calls)."""
    from cheetah_jax.solvers.run import run_solver

    overrides = ["solver.name='enumerate'", "solver.enumerate.batch=16", "solver.enumerate.workers=2"]
    return {backend: run_solver(load_plan_config(CONFIGS / "tiny.toml",
                                                 [*overrides, f"solver.enumerate.backend='{backend}'"]))
            for backend in ("ipopt", "jax")}


def test_jax_enumeration_certifies_what_ipopt_certifies_at_its_cost(enumerations):
    ipopt, jax_plan = enumerations["ipopt"], enumerations["jax"]
    assert jax_plan.solver.verification.ok and jax_plan.status == "feasible"
    assert jax_plan.solver.compile_time_s is not None and jax_plan.solver.details["backend"] == "jax"
    assert jax_plan.solver.details["batch"] == 8  # 16 schedules, batches of 16 asked: cut so both threads get one
    table = {row["sequence"]: row for row in jax_plan.solver.details["table"]}
    assert len(table) == 16 and not any(row["status"] == "skipped (time limit)" for row in table.values())
    for row in ipopt.solver.details["table"]:
        if row["verified"]:
            assert table[row["sequence"]]["verified"], row["sequence"]
            assert table[row["sequence"]]["cost"] <= row["cost"] * (1 + 1e-4), row["sequence"]
    assert jax_plan.objective <= ipopt.objective * (1 + 1e-4)


def test_the_enumeration_takes_the_verifiers_word_not_the_solvers_status(enumerations, monkeypatch):
    """Every point a solve ends at is verified: a certified plan counts even when the interior point calls its end
    infeasible (its line search once stalled at a violation of 1.7e-8, over its own 1e-8), and an uncertified one
    never does."""
    import dataclasses as dc

    from cheetah_jax.optim.solution import OptimStatus
    from cheetah_jax.solvers.run import run_solver

    real = fc.solve_schedules

    def stale_status(*args, **kwargs):
        result = real(*args, **kwargs)
        return dc.replace(result, status=np.full_like(result.status, int(OptimStatus.INFEASIBLE)))

    monkeypatch.setattr(fc, "solve_schedules", stale_status)
    plan = run_solver(load_plan_config(CONFIGS / "tiny.toml", [
        "solver.name='enumerate'", "solver.enumerate.batch=16", "solver.enumerate.workers=2",
        "solver.enumerate.backend='jax'"]))
    before = {row["sequence"]: row for row in enumerations["jax"].solver.details["table"]}
    table = plan.solver.details["table"]
    assert all(row["status"] == "infeasible" and not row["converged"] for row in table)
    assert {r["sequence"] for r in table if r["verified"]} == {s for s, r in before.items() if r["verified"]}
    assert all(row["cost"] is None for row in table if not row["verified"])
    assert plan.status == "feasible" and plan.solver.verification.ok
    assert plan.objective == pytest.approx(enumerations["jax"].objective)


def test_a_fixed_schedule_keeps_a_certified_point_its_solver_did_not_call_converged(monkeypatch):
    from cheetah_jax.optim.solution import OptimStatus
    from cheetah_jax.solvers.run import run_solver

    real = fc.solve_schedules
    monkeypatch.setattr(fc, "solve_schedules", lambda *a, **k: dataclasses.replace(
        real(*a, **k), status=np.full(1, int(OptimStatus.INFEASIBLE))))
    overrides = ["solver.name='fixed_schedule'", "solver.fixed_schedule.backend='jax'"]
    kept = run_solver(load_plan_config(CONFIGS / "tiny.toml", [*overrides, "solver.fixed_schedule.schedule='DD'"]))
    assert kept.status == "feasible" and kept.solver.verification.ok
    assert kept.solver.details["optim_status"] == "infeasible" and "is certified" in kept.solver.message
    stuck = run_solver(load_plan_config(CONFIGS / "tiny.toml", [*overrides, "solver.fixed_schedule.schedule='..'"]))
    assert stuck.status == "no_solution" and "may not fit the task" in stuck.solver.message


def test_the_jax_fixed_schedule_backend_plans_what_ipopt_plans():
    from cheetah_jax.solvers.run import run_solver

    plans = {backend: run_solver(load_plan_config(CONFIGS / "tiny.toml", [
        "solver.name='fixed_schedule'", "solver.fixed_schedule.schedule='DD'",
        f"solver.fixed_schedule.backend='{backend}'"])) for backend in ("ipopt", "jax")}
    assert all(p.solver.verification.ok for p in plans.values())
    assert plans["jax"].objective == pytest.approx(plans["ipopt"].objective, rel=1e-4)


def test_plan_records_and_prints_where_its_seconds_went(tmp_path, capsys):
    import json

    from cheetah_jax.cli import main as cli_main

    argv = ["plan", str(CONFIGS / "tiny.toml"), "--solver", "fixed_schedule", "--out", str(tmp_path),
            "--set", "solver.fixed_schedule.schedule='DD'", "--set", "solver.fixed_schedule.backend='jax'"]
    assert cli_main(argv) == 0
    recorded = json.loads((tmp_path / "plan.json").read_text())["solver"]["phases"]
    totals = recorded["totals_s"]
    for name in ("imports", "problem build", "iterations", "verification", "writing"):
        assert totals[name] >= 0.0
    [program] = [e for e in recorded["events"] if e["event"] == "program"]
    assert program["what"] == "the fixed-contact interior point for 2 x 3 knots, batch 1"
    assert program["source"] in ("traced", "loaded", "in process")
    assert ("compile or cache load" in totals) == (program["source"] != "in process")
    printed = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("time spent"))
    assert "iterations" in printed and "writing" in printed


def test_a_jax_enumeration_past_its_time_limit_skips_and_says_so(monkeypatch):
    from cheetah_jax.relaxed.second_order import fixed_contact as fc
    from cheetah_jax.solvers.run import run_solver

    real = fc.solve_schedules
    monkeypatch.setattr(fc, "solve_schedules", lambda *a, **k: (time.sleep(1.5), real(*a, **k))[1])
    plan = run_solver(load_plan_config(CONFIGS / "tiny.toml", [
        "solver.name='enumerate'", "solver.enumerate.backend='jax'", "solver.enumerate.batch=8",
        "solver.enumerate.workers=1", "solver.time_limit=1.0"]))
    table = plan.solver.details["table"]
    assert plan.status in ("time_limit", "no_solution") and "time limit of 1 s hit" in plan.solver.message
    assert sum(row["status"] == "skipped (time limit)" for row in table) >= 8  # the second batch never started


def test_on_a_slope_standing_feet_stay_on_the_terrain_and_ipopt_agrees():
    """On a slope a standing foot's terrain rows become one equality (no variable bound can pin it there)."""
    from cheetah_jax.solvers import nlp

    problem = program.Problem.from_config(make_config(terrain="slope", angle_deg=8.0))
    fcp = fc.fixed_contact_program(problem)
    assert fcp.nlp.n_equalities == np.size(program.equality_residuals(
        problem, program.initial_guess(problem), np)) + 2 * problem.n_knots
    schedule = program.parse_sequence("DD")
    result = fc.solve_schedules(fcp, problem, [schedule])
    check = fc.certify(problem, result)[0]
    casadi_nlp = nlp.build_nlp(problem)
    ipopt = nlp.solve_fixed_contacts(nlp.ipopt(casadi_nlp), casadi_nlp, problem, program.variable_bounds(problem),
                                     schedule)
    assert ipopt.success and check.ok, check.summary()
    assert OptimStatus(int(result.status[0])) is OptimStatus.CONVERGED
    assert result.cost[0] <= ipopt.objective * (1 + 1e-4)
