"""The relaxed planner on the tiny instance (2 phases x 3 knots): both pipelines (interior-point stages and
schedule search; first-order homotopy and polish), certification, batching, determinism, the time limit,
sensitivity, the Ipopt peer and the CLI. Compiled programs are shared by the module."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from cheetah_jax.config import ConfigError, load_plan_config  # noqa: E402
from cheetah_jax.program import Problem  # noqa: E402
from cheetah_jax.relaxed.first_order import planner
from cheetah_jax.relaxed import search
from cheetah_jax.relaxed.second_order import newton_homotopy, sensitivity, staged  # noqa: E402
from cheetah_jax.robot import resolve_plan_config  # noqa: E402
from cheetah_jax.solvers.run import run_solver  # noqa: E402
from cheetah_jax.solvers.status import PlanStatus  # noqa: E402
from cheetah_jax.verify import verify_variables  # noqa: E402

CONFIG = "configs/tiny.toml"


@pytest.fixture(scope="module")
def tiny():
    cfg = resolve_plan_config(load_plan_config(CONFIG))
    return cfg, Problem.from_config(cfg)


def first_order(cfg, **changes):
    return dataclasses.replace(cfg.solver.relaxed, inner="lbfgs", **changes)


@pytest.fixture(scope="module")
def planned(tiny):
    """``planned(inner)``: the pipeline with that inner solver on the tiny task, (best, report), run once."""
    cfg, problem = tiny

    @functools.cache
    def plan(inner: str):
        return search.plan(problem, dataclasses.replace(cfg.solver.relaxed, inner=inner), seed=0)

    return plan


# The first-order pipeline (inner = "lbfgs" | "adam") is no longer the default: its tests are slow ones.
FIRST_ORDER = pytest.param("lbfgs", marks=pytest.mark.slow)


@pytest.mark.slow
def test_first_order_homotopy_makes_contacts_binary(planned):
    _, report = planned("lbfgs")
    final = np.array(report["final_non_integrality"])
    # sum c (1 - c) over the 4 contacts; 1e-6 means every contact within ~1e-6 of 0 or 1
    assert final.min() <= 1e-6
    assert np.all(final <= 1.0)


@pytest.mark.parametrize("inner", ["newton", FIRST_ORDER])
def test_best_plan_verifies(tiny, planned, inner):
    _, problem = tiny
    best, report = planned(inner)
    assert best is not None and report["certified"] >= 1 and not report["cut"]
    assert verify_variables(problem, best.variables).ok
    assert set(np.unique(best.variables.contact)) <= {0.0, 1.0}
    rows = report["schedules" if inner == "newton" else "starts"]
    assert all(row["failed_groups"] for row in rows if not row["verified"])


def test_newton_pipeline_finds_the_enumerations_best_plan(tiny, planned):
    """The schedule search's best certified plan is the cheapest of all 16 sequences (Ipopt enumeration)."""
    from cheetah_jax.solvers import nlp
    from cheetah_jax.solvers.enumerate import all_schedules
    from cheetah_jax import program

    _, problem = tiny
    best, report = planned("newton")
    casadi_nlp = nlp.build_nlp(problem)
    solver = nlp.ipopt(casadi_nlp)
    bounds = program.variable_bounds(problem)
    costs = [r.objective for r in (nlp.solve_fixed_contacts(solver, casadi_nlp, problem, bounds, s)
                                   for s in all_schedules(problem.n_phases))
             if r.success and verify_variables(problem, r.variables).ok]
    assert best.objective <= min(costs) * (1 + 1e-4)
    assert report["roundings"] and report["schedules"][0]["schedule"] in report["roundings"]


def test_the_best_schedules_every_one_flip_neighbour_is_solved_and_none_certified_cheaper(tiny, planned):
    """A narrow search (the rounding and one flip first) still ends at a local optimum over single flips."""
    from cheetah_jax import program
    from cheetah_jax.relaxed.second_order import schedule_search as ss

    cfg, problem = tiny
    options = dataclasses.replace(cfg.solver.relaxed, search_width=2, search_flips=1)
    best, report = search.plan(problem, options, seed=0)
    rows = {row["schedule"]: row for row in report["schedules"]}  # a schedule solved again: its last solve
    again = [row["schedule"] for row in report["schedules"] if row["move"] == "re-solve"]
    assert len(rows) == len(report["schedules"]) - len(again)  # solved twice only to lift an early stop
    assert all(rows[label]["status"] != ss.STOPPED_EARLY for label in again)
    assert any(row["move"] == "one-flip" for row in rows.values())  # the local search ran
    neighbours = [program.sequence_label(s) for s in ss.flipped(program.parse_sequence(report["best_schedule"]), 1)]
    assert set(neighbours) <= set(rows)
    assert not [n for n in neighbours if rows[n]["verified"] and rows[n]["objective"] < best.objective]
    assert report["one_flip_optimal"]


def test_warm_started_moves_certify_the_same_best_plan(tiny, planned):
    """Moves started from their centre's plan (search_warm_start) reach the cold search's best plan on tiny."""
    cfg, problem = tiny
    cold, _ = planned("newton")
    options = dataclasses.replace(cfg.solver.relaxed, search_width=2, search_flips=1, search_warm_start=True)
    best, report = search.plan(problem, options, seed=0)
    assert best is not None and best.verification.ok and report["one_flip_optimal"]
    assert any(row["move"] == "one-flip" for row in report["schedules"])  # warm-started moves ran
    assert best.objective <= cold.objective * (1 + 1e-4)


def test_scholtes_continuation_certifies(tiny):
    cfg, problem = tiny
    options = dataclasses.replace(cfg.solver.relaxed, continuation="scholtes", starts=2)
    best, report = search.plan(problem, options, seed=0)
    assert best is not None and verify_variables(problem, best.variables).ok
    assert report["stages_run"] == options.penalty_stages


def test_a_start_finds_a_schedule_when_a_rounding_of_it_is_new():
    same, leaning, other = np.array([[0.9, 0.005]]), np.array([[0.9, 0.05]]), np.array([[0.2, 0.9]])
    # roundings [c >= 1/2] and [c > 0.01]: `leaning` rounds like `same` at 1/2 but leans on its second foot
    assert newton_homotopy.finds_new(np.stack([same, same, leaning, other, leaning]), set()) == [
        True, False, True, True, False]
    assert [list(g) for g in newton_homotopy.start_groups(5, 2)] == [[0, 1], [2, 3], [4]]
    assert [list(g) for g in newton_homotopy.start_groups(3, 0)] == [[0, 1, 2]]


def test_starts_stop_once_one_finds_nothing_new_and_the_plan_is_that_of_the_starts_run(tiny):
    cfg, problem = tiny
    grouped = dataclasses.replace(cfg.solver.relaxed, starts=6, start_group=1)
    best, report = search.plan(problem, grouped, seed=0)
    k = report["starts_run"]
    assert 2 <= k < 6 and len(report["homotopy_iterations"]) == k  # the tiny task's starts repeat early
    every = dataclasses.replace(cfg.solver.relaxed, starts=k, start_group=0)
    same_best, same = search.plan(problem, every, seed=0)
    assert same["starts_run"] == k and same["homotopy_iterations"] == report["homotopy_iterations"]
    untimed = lambda rows: [{k: v for k, v in row.items() if k != "done_s"} for row in rows]  # noqa: E731
    assert untimed(same["schedules"]) == untimed(report["schedules"]) and same_best.objective == best.objective
    # when the first certified plan and the returned one were found, in seconds of solving
    assert 0 < report["first_certified_s"] <= report["best_found_s"] <= report["batch_time_s"] + 1e-9


def test_a_looser_tolerance_on_the_early_homotopy_stages_saves_their_iterations(tiny):
    cfg, problem = tiny
    relaxed = staged.relaxed_program(problem, cfg.solver.relaxed.continuation)
    x0 = search.staged_starts(relaxed, search.prepare(problem, cfg.solver.relaxed, 0))
    strict, loose = (dataclasses.replace(cfg.solver.relaxed, early_stage_tolerance=tol) for tol in (1e-6, 1e-2))
    assert [tol for *_, tol in newton_homotopy.stage_values(loose)] == [1e-2] * (loose.penalty_stages - 1) + [1e-6]
    tight, early = (newton_homotopy.run(problem, options, x0) for options in (strict, loose))
    assert early.iterations[:-1].sum() < tight.iterations[:-1].sum()  # one compiled program served both
    assert np.all(early.status[-1] == 0) and np.all(tight.status[-1] == 0)  # the last stage converges at 1e-6


def test_newton_pipeline_stops_at_the_deadline_with_what_it_has(tiny, planned):
    import time

    cfg, problem = tiny
    _, report = search.plan(problem, cfg.solver.relaxed, seed=0, deadline=time.time() - 1.0)
    assert report["cut"] and report["stages_run"] == 0 and report["schedules"] == []


@pytest.mark.parametrize("inner", ["newton", FIRST_ORDER])
def test_same_seed_gives_identical_plan(tiny, planned, inner):
    cfg, problem = tiny
    again, _ = search.plan(problem, dataclasses.replace(cfg.solver.relaxed, inner=inner), seed=0)
    best, _ = planned(inner)
    for a, b in zip(best.variables, again.variables):
        np.testing.assert_array_equal(a, b)


def test_threads_change_the_time_not_the_plan(tiny, planned):
    """The homotopy's starts and the search's solves on one thread give the plan of the default (one per core) to
    the last bit, through the same schedules in the same order."""
    cfg, problem = tiny
    alone, report = search.plan(problem, dataclasses.replace(cfg.solver.relaxed, threads=1), seed=0)
    best, default = planned("newton")
    for a, b in zip(best.variables, alone.variables):
        np.testing.assert_array_equal(a, b)
    assert [r["schedule"] for r in report["schedules"]] == [r["schedule"] for r in default["schedules"]]


@pytest.mark.slow
def test_batched_equals_one_at_a_time(tiny):
    # vmap and a sequential map compile to different XLA programs, so their last bits differ; starts whose
    # rounded schedule is infeasible then diverge chaotically in the polish. What must agree: the rounded
    # schedules, which starts are certified, and the certified plans.
    cfg, problem = tiny
    options = first_order(cfg)
    prepared = search.prepare(problem, options, 0)
    pattern = search.constraint_pattern(problem, prepared.scale, prepared.starts[0])
    args = (problem, prepared.scale, prepared.box, jnp.asarray(prepared.starts))
    outcomes = []
    for width in (0, 1):  # the whole batch vmapped; one start at a time
        settings = planner.settings_from_options(dataclasses.replace(options, vmap_width=width))
        candidates = planner.solve_starts(*args, pattern=pattern, settings=settings)
        _, rows = search.certify(prepared, candidates)
        outcomes.append(rows)
    batched, single = outcomes
    assert [r["contacts"] for r in batched] == [r["contacts"] for r in single]
    assert [r["verified"] for r in batched] == [r["verified"] for r in single]
    assert any(r["verified"] for r in batched)
    for a, b in zip(batched, single):
        if a["verified"]:
            np.testing.assert_allclose(a["objective"], b["objective"], rtol=1e-8)


def test_sensitivity_matches_finite_differences(tiny, planned):
    _, problem = tiny
    best, _ = planned("newton")
    refined = sensitivity.refine(problem, best.variables)
    assert float(refined.solution.stats.violation) <= 1e-8
    assert refined.objective <= best.objective * (1 + 1e-6)  # the physical bounds keep the planner's optimum
    gradient = sensitivity.cost_gradient(problem, refined)
    for name in ("distance", "mass"):
        step = 1e-3 * max(1.0, abs(getattr(problem, name)))
        values = []
        for sign in (1, -1):
            moved = dataclasses.replace(problem, **{name: getattr(problem, name) + sign * step})
            values.append(sensitivity.refine(moved, best.variables, refined).objective)
        finite_difference = (values[0] - values[1]) / (2 * step)
        np.testing.assert_allclose(float(getattr(gradient, name)), finite_difference, rtol=2e-2, atol=1e-6)
    assert abs(float(gradient.distance)) > 1e-2  # a real dependence, not two zeros agreeing


def test_ipopt_peer_certifies_the_tiny_task_at_the_enumerations_best(tiny):
    """Its homotopy ends with the front foot's first contact held at 0.07 by its force row, whose rounding ("HD")
    is infeasible; the schedule search goes on to the enumeration's best, "DH" (0.267745, test_fixed_contact)."""
    cfg, _ = tiny
    cfg = dataclasses.replace(cfg, solver=dataclasses.replace(
        cfg.solver, name="ipopt", relaxed=dataclasses.replace(cfg.solver.relaxed, starts=2)))
    plan = run_solver(cfg)
    details = plan.solver.details
    assert details["starts_run"] == 2 and details["schedules"][0]["move"] == "relaxation"
    assert plan.status == PlanStatus.FEASIBLE.value and plan.solver.verification.ok
    assert details["best_schedule"] == "DH" and plan.objective == pytest.approx(0.267745, rel=1e-4)


def test_ipopt_peers_early_stop_ends_infeasible_schedules_and_lets_the_feasible_one_converge(tiny):
    """The JAX interior point's stall test on Ipopt's iterates, at Ipopt's window 20 and decrease 0.9: the
    infeasible "F." and "H." stop at 39 iterations (Ipopt alone declares them infeasible after 220 and 160), the
    feasible "DH" converges untouched."""
    from cheetah_jax import program
    from cheetah_jax.config import IpoptOptions
    from cheetah_jax.solvers import ipopt_schedules, nlp

    _, problem = tiny
    options = IpoptOptions()
    casadi_nlp = nlp.build_nlp(problem)
    stall = ipopt_schedules.StallStop(casadi_nlp, options.stall_decrease)
    solver = nlp.ipopt(casadi_nlp, max_iter=500, iteration_callback=stall)
    bounds = program.variable_bounds(problem)
    for label, infeasible in (("DH", False), ("F.", True), ("H.", True)):
        stall.arm(options.stall_window)
        result = nlp.solve_fixed_contacts(solver, casadi_nlp, problem, bounds, program.parse_sequence(label))
        assert stall.stopped is infeasible and result.success is not infeasible, label
        assert result.iterations < 2 * options.stall_window + 1 if infeasible else verify_variables(
            problem, result.variables).ok
    stall.arm(0)  # off: Ipopt runs to its own verdict
    nlp.solve_fixed_contacts(solver, casadi_nlp, problem, bounds, program.parse_sequence("F."))
    assert not stall.stopped


def test_bad_relaxed_option_is_a_config_error():
    with pytest.raises(ConfigError, match="solver.relaxed.starts"):
        load_plan_config(CONFIG, ["solver.relaxed.starts=0"])
    with pytest.raises(ConfigError, match="solver.relaxed.inner"):
        load_plan_config(CONFIG, ["solver.relaxed.inner='bfgs'"])
    with pytest.raises(ConfigError, match="stall_decrease"):
        load_plan_config(CONFIG, ["solver.ipopt.stall_decrease=1.5"])
    with pytest.raises(ConfigError, match="solver.relaxed.tau_end"):
        load_plan_config(CONFIG, ["solver.relaxed.tau_end=1.0", "solver.relaxed.tau_start=0.1"])


def test_a_newton_solve_runs_in_a_child_until_its_programs_are_saved_then_in_this_process(tiny, monkeypatch,
                                                                                        tmp_path):
    from cheetah_jax import compilation
    from cheetah_jax.solvers import relaxed as relaxed_solver
    from cheetah_jax.solvers.output import SolverOutput, StartUse

    cfg, problem = tiny
    monkeypatch.setattr(compilation, "programs_dir", lambda: tmp_path)
    where = []

    def solve_here(*args):
        where.append("here")
        return SolverOutput(None, PlanStatus.NO_SOLUTION, None, start=StartUse(False), details={"cut": False})

    def in_child(target, args, *rest, **kwargs):
        where.append("child")
        return target(*args)  # as the child would, in this process: no spawn in a unit test

    monkeypatch.setattr(relaxed_solver, "_solve_here", solve_here)
    monkeypatch.setattr(relaxed_solver, "solve_before", in_child)
    monkeypatch.setattr(relaxed_solver, "enable_compilation_cache", lambda: None)
    for _ in range(2):
        relaxed_solver.solve(problem, cfg.solver, None, 1e-5)
    assert where == ["child", "here", "here"]  # the child's full solve saved its programs: the next one stays here
    other = dataclasses.replace(cfg.solver, relaxed=dataclasses.replace(cfg.solver.relaxed, starts=3))
    relaxed_solver.solve(problem, other, None, 1e-5)  # other options, other programs: a child again
    assert where[3:] == ["child", "here"]
