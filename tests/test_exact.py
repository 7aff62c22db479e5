"""Exact solvers on the tiny instance (2 phases x 3 knots): SCIP's proof against enumeration and Bonmin.

Each solver runs once per module (fixtures); the tests read the plans. SCIP stops at a 5 % gap, so "no worse
than the best enumerated cost" is checked within that certified gap, and its dual bound must lie below the cost
of every verified plan of the instance, whoever found it.
"""

from __future__ import annotations

import json
import re
import time

import numpy as np
import pytest

from cheetah_jax.config import ConfigError, ScipOptions, load_plan_config
from cheetah_jax.plan import load_plan, save_plan
from cheetah_jax.program import NUMPY, Layout, Problem, Variables, parse_sequence, sequence_label, variable_bounds
from cheetah_jax.solvers import bonmin, enumerate as enumeration, scip, tightening
from cheetah_jax.solvers.run import run_solver
from cheetah_jax.robot import resolve_plan_config
from cheetah_jax.solvers.status import PlanStatus
from cheetah_jax.verify import verify, verify_variables

from conftest import CONFIGS

GAP = 0.05


def tiny(*overrides: str):
    return load_plan_config(CONFIGS / "tiny.toml", overrides)


@pytest.fixture(scope="module")
def enumerated():
    return run_solver(tiny('solver.name="enumerate"'))


@pytest.fixture(scope="module")
def scip_plan():
    return run_solver(tiny('solver.name="scip"', f"solver.gap_limit={GAP}"))


@pytest.fixture(scope="module")
def bonmin_plan():
    return run_solver(tiny('solver.name="bonmin"'))


def verified_costs(*plans) -> list[float]:
    costs = [p.objective for p in plans if p.status in ("optimal", "feasible", "time_limit")]
    for p in plans:
        costs += [row["cost"] for row in p.solver.details.get("table", []) if row["verified"]]
    return costs


def test_enumeration_tries_every_sequence_and_returns_the_best_verified_one(enumerated):
    table = enumerated.solver.details["table"]
    assert len(table) == 16 and len({row["sequence"] for row in table}) == 16
    assert all(row["status"] != enumeration.SKIPPED for row in table) and enumerated.solver.details["n_errors"] == 0
    best = min(row["cost"] for row in table if row["verified"])
    assert enumerated.status == PlanStatus.FEASIBLE.value
    assert enumerated.objective == pytest.approx(best)
    assert "local" in enumerated.solver.guarantee


def test_scip_optimum_is_no_worse_than_the_best_enumerated_cost(scip_plan, enumerated):
    assert scip_plan.status == PlanStatus.OPTIMAL.value, scip_plan.solver.details["scip_status"]
    assert scip_plan.solver.gap <= GAP
    assert scip_plan.objective <= enumerated.objective * (1 + GAP) + 1e-6


def test_scip_dual_bound_is_below_every_verified_plan(scip_plan, enumerated, bonmin_plan):
    dual = scip_plan.solver.dual_bound
    costs = verified_costs(scip_plan, enumerated, bonmin_plan)
    assert len(costs) >= 4
    assert all(dual <= cost + 1e-7 for cost in costs)


def test_every_returned_plan_passes_the_verifier(scip_plan, enumerated, bonmin_plan):
    for plan in (scip_plan, enumerated, bonmin_plan):
        assert plan.solver.verification.ok, (plan.solver.name, plan.solver.verification)
        assert verify(plan).ok
    assert "local" in bonmin_plan.solver.guarantee
    assert bonmin_plan.status == PlanStatus.FEASIBLE.value


def test_incumbent_history_is_ordered_and_bounds_are_consistent(scip_plan):
    history = scip_plan.solver.history
    times = [row.time_s for row in history]
    assert times == sorted(times) and history[-1].event == "final"
    incumbents = [row.primal for row in history if row.event == "incumbent"]
    assert incumbents and all(a >= b - 1e-9 for a, b in zip(incumbents, incumbents[1:]))
    assert all(row.dual <= row.primal + 1e-9 for row in history if None not in (row.dual, row.primal))


def test_tightened_bounds_and_objective_bound_hold_for_every_verified_plan(scip_plan, enumerated, bonmin_plan):
    cfg = resolve_plan_config(tiny())
    problem = Problem.from_config(cfg)
    layout = Layout(problem)
    lower, upper = (layout.flatten(b, NUMPY) for b in variable_bounds(problem))
    plans = [scip_plan, enumerated, bonmin_plan]
    for plan in plans:
        z = layout.flatten(Variables(*plan.variables), NUMPY)
        assert np.all(z >= lower - 1e-7) and np.all(z <= upper + 1e-7), plan.solver.name
    bound = tightening.objective_lower_bound(problem, ScipOptions(objective_bound="report"))
    assert 0 < bound <= min(verified_costs(*plans)) + 1e-9


def test_a_fixed_schedule_reproduces_its_row_of_the_enumeration(enumerated):
    table = enumerated.solver.details["table"]
    verified_row = min((row for row in table if row["verified"]), key=lambda row: row["cost"])
    failed_row = next(row for row in table if not row["converged"])
    for row in (verified_row, failed_row):
        plan = run_solver(tiny('solver.name="fixed_schedule"', f'solver.fixed_schedule.schedule="{row["sequence"]}"'))
        assert plan.solver.details["return_status"] == row["status"]
        if row["verified"]:
            assert plan.status == PlanStatus.FEASIBLE.value and plan.solver.verification.ok
            assert plan.objective == pytest.approx(row["cost"], rel=1e-6)
            assert sequence_label(plan.variables.contact) == row["sequence"]
        else:
            assert plan.status == PlanStatus.NO_SOLUTION.value and plan.variables is None


@pytest.mark.parametrize("schedule, message", [("H.F", "one letter per phase"), ("HX", "letters ['X']")])
def test_a_fixed_schedule_of_the_wrong_length_or_letters_is_a_config_error(schedule, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        resolve_plan_config(tiny('solver.name="fixed_schedule"', f'solver.fixed_schedule.schedule="{schedule}"'))


def test_a_start_plan_is_accepted_and_a_time_limit_that_cuts_the_search_keeps_it(enumerated, tmp_path):
    save_plan(tmp_path / "start.json", enumerated)
    start = load_plan(tmp_path / "start.json")
    # a limit of 1 ms is past before the search starts, on any machine
    plan = run_solver(tiny('solver.name="scip"', "solver.time_limit=0.001", "solver.gap_limit=0"), start=start)
    assert plan.solver.start.accepted is True
    assert plan.status == PlanStatus.TIME_LIMIT.value
    assert plan.objective <= enumerated.objective + 1e-9
    assert plan.solver.verification.ok
    save_plan(tmp_path / "plan.json", plan)
    assert load_plan(tmp_path / "plan.json").solver.history == plan.solver.history


def test_a_task_beyond_reach_is_proven_infeasible_and_reach_is_named():
    plan = run_solver(tiny('solver.name="scip"', "task.distance=1.5"))
    assert plan.status == PlanStatus.INFEASIBLE.value
    assert "reach" in plan.solver.message
    assert plan.variables is None


def test_enumeration_refuses_per_knot_contacts_and_too_many_phases():
    with pytest.raises(ConfigError, match="contact_per"):
        tiny('solver.name="enumerate"', 'grid.contact_per="knot"')
    with pytest.raises(ConfigError, match="16384 contact sequences"):
        tiny('solver.name="enumerate"', "grid.phases=7", "task.duration=1.4")


def test_status_maps():
    assert scip.map_status("gaplimit", True) is PlanStatus.OPTIMAL
    assert scip.map_status("timelimit", True) is PlanStatus.TIME_LIMIT
    assert scip.map_status("timelimit", False) is PlanStatus.NO_SOLUTION
    assert scip.map_status("nodelimit", True) is PlanStatus.TIME_LIMIT
    assert scip.map_status("infeasible", False) is PlanStatus.INFEASIBLE
    assert scip.map_status("unbounded", False) is PlanStatus.ERROR
    assert bonmin.map_status("SUCCESS", lambda: True) is PlanStatus.FEASIBLE
    assert bonmin.map_status("LIMIT_EXCEEDED", lambda: False) is PlanStatus.NO_SOLUTION
    assert bonmin.map_status("MINLP_ERROR", lambda: True) is PlanStatus.ERROR
    assert sequence_label(np.array([[1, 1], [0, 0], [1, 0], [0, 1]])) == "D.FH"
    assert sequence_label(parse_sequence("H.F.")) == "H.F." and parse_sequence("").shape == (0, 2)
    assert scip.relative_gap(1.1, 1.0) == pytest.approx(0.1) and scip.relative_gap(1.0, None) is None
    assert scip.relative_gap(1.0, -1.0) is None and scip.relative_gap(2.0, 2.0) == 0.0


def test_each_scip_emphasis_sets_its_own_parameters():
    import pyscipopt

    def params(emphasis: str) -> dict:
        model = pyscipopt.Model()
        scip.configure(model, tiny().solver, ScipOptions(emphasis=emphasis), 10.0)
        return model.getParams()

    default, feasibility, aggressive = (params(e) for e in ("default", "feasibility", "aggressive_heuristics"))
    assert feasibility != default and aggressive != default and feasibility != aggressive
    assert default["limits/time"] == feasibility["limits/time"] == aggressive["limits/time"] == 10.0
    with pytest.raises(ConfigError, match="emphasis"):
        tiny("solver.scip.emphasis='fast'")


@pytest.mark.parametrize("case", [dict(task="translate", distance=0.2), dict(task="stand", scheme="trapezoidal"),
                                  dict(task="translate", terrain="slope", angle_deg=10.0, distance=0.2)])
def test_plans_solved_with_the_physical_bounds_lie_inside_the_tightened_ones(case, problem_factory):
    """Tightening must cut no plan: fixed-contact optima found without it satisfy it."""
    from cheetah_jax.program import initial_guess, with_fixed_contacts
    from cheetah_jax.program.bounds import physical_bounds, tighten_bounds
    from cheetah_jax.solvers import nlp

    problem = problem_factory(**case)
    lower, upper = physical_bounds(problem)
    problem_nlp = nlp.build_nlp(problem, lower, upper)
    solver = nlp.ipopt(problem_nlp)
    layout = problem_nlp.layout
    tight_lo, tight_hi = (layout.flatten(b, NUMPY) for b in tighten_bounds(problem, lower, upper))
    bound = tightening.objective_lower_bound(problem, ScipOptions(objective_bound="report"))
    checked = 0
    for schedule in ([[1, 1], [1, 1]], [[1, 1], [1, 0]], [[1, 1], [0, 1]]):
        lo, hi = with_fixed_contacts(lower, upper, schedule)
        result = nlp.solve(solver, problem_nlp, initial_guess(problem, np.array(schedule, float)),
                           lbx=layout.flatten(lo, NUMPY), ubx=layout.flatten(hi, NUMPY))
        if not (result.success and verify_variables(problem, result.variables).ok):
            continue
        checked += 1
        assert np.all(result.z >= tight_lo - 1e-7) and np.all(result.z <= tight_hi + 1e-7)
        assert result.objective >= bound - 1e-9
    assert checked >= 1


def test_a_solver_crash_is_reported_as_an_error_and_the_plan_still_saves(monkeypatch, tmp_path):
    def crash(*args, **kwargs):
        raise RuntimeError("planted crash")

    monkeypatch.setattr(scip.ScipProgram, "add_rows", crash)
    plan = run_solver(tiny('solver.name="scip"', "solver.time_limit=5"))
    assert plan.status == PlanStatus.ERROR.value and "planted crash" in plan.solver.error
    save_plan(tmp_path / "plan.json", plan)
    assert load_plan(tmp_path / "plan.json").status == PlanStatus.ERROR.value


def test_casadi_nlp_rows_and_penalty_match_the_program(problem_factory):
    import casadi

    from cheetah_jax.program import CONSTRAINT_GROUPS, initial_guess, objective
    from cheetah_jax.solvers import nlp

    problem = problem_factory(task="translate", distance=0.2)
    problem_nlp = nlp.build_nlp(problem)
    v = initial_guess(problem)._replace(contact=np.full(problem.contact_shape, 0.3))
    z = problem_nlp.layout.flatten(v, NUMPY)
    g, f = casadi.Function("gf", [problem_nlp.x, problem_nlp.p], [problem_nlp.g, problem_nlp.f])(z, 2.0)
    expected = np.concatenate([np.ravel(group.residual(problem, v, NUMPY)) for group in CONSTRAINT_GROUPS])
    assert np.allclose(np.asarray(g).ravel(), expected, atol=1e-10)
    penalty = 2.0 * np.sum(0.3 * 0.7 * np.ones(problem.contact_shape))
    assert float(f) == pytest.approx(float(objective(problem, v, NUMPY)) + penalty, rel=1e-10)
    assert sum(problem_nlp.discrete) == v.contact.size


def test_cli_plans_the_committed_bound_and_writes_provenance(tmp_path):
    from cheetah_jax import cli

    assert cli.main(["plan", str(CONFIGS / "bound.toml"), "--out", str(tmp_path), "--set", "solver.time_limit=600.0"]) == 0
    plan = load_plan(tmp_path / "plan.json")
    assert plan.status == PlanStatus.FEASIBLE.value and verify(plan).ok
    assert sequence_label(plan.variables.contact) == "H.F."
    assert {"git_revision", "versions"} <= set(json.loads((tmp_path / "provenance.json").read_text()))


def test_bonmin_takes_a_certified_start_as_its_incumbent_and_returns_only_as_good_or_better(enumerated):
    plan = run_solver(tiny('solver.name="bonmin"', "solver.node_limit=5"), start=enumerated)
    assert "incumbent" in plan.solver.start.mode
    assert plan.solver.start.objective == pytest.approx(enumerated.objective)
    assert verify(plan).ok and plan.objective <= enumerated.objective * (1 + 1e-9)


def test_bonmin_stopped_at_its_limit_returns_its_certified_start(enumerated):
    plan = run_solver(tiny('solver.name="bonmin"', "solver.time_limit=0.001"), start=enumerated)
    assert plan.status == PlanStatus.TIME_LIMIT.value and "its start, kept" in plan.solver.message
    assert verify(plan).ok and plan.objective == pytest.approx(enumerated.objective)


def test_bonmin_takes_a_start_the_verifier_rejects_as_an_initial_point_only(enumerated):
    problem = Problem.from_config(resolve_plan_config(tiny()))
    moved = enumerated.variables._replace(body=enumerated.variables.body + 0.1)
    use = bonmin.offer_start(problem, moved, 1e-5)
    assert use.accepted and use.objective is None and "not an incumbent" in use.reason
    assert not bonmin.offer_start(problem, moved._replace(body=moved.body[:2]), 1e-5).accepted


def test_bonmins_cpu_time_limit_is_the_wall_time_left_at_the_measured_cpu_share():
    since_wall, since_cpu = time.time(), time.process_time()
    time.sleep(0.2)  # asleep: a CPU share near 0, floored
    left = bonmin.cpu_seconds_left(time.time() + 100.0, since_wall, since_cpu)
    assert left == pytest.approx(100.0 * bonmin.MIN_CPU_SHARE * bonmin.CPU_MARGIN, rel=0.01)
    with pytest.raises(ConfigError, match="node_iterations"):
        tiny('solver.name="bonmin"', "solver.bonmin.node_iterations=0")
