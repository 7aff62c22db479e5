"""Solvers stop at ``solver.time_limit`` on a task they cannot finish, and say that the limit was hit.

No verdict here depends on the machine's speed: each solver gets a deadline already past when it starts (1 ms), so
on any machine it must notice the limit and say so. How closely each solver keeps a real limit (10 % + 5 s) is a
measurement, made by ``benchmarks/time_limits.py`` (results/reliability/), never asserted in a test.
"""

from __future__ import annotations

import dataclasses
import time

import pytest

from cheetah_jax.config import load_toml, plan_config_from_dict
from cheetah_jax.solvers.nlp import DeadlineIpopt
from cheetah_jax.solvers.run import run_solver
from conftest import CONFIGS

PAST = 0.001  # s: over before any solver has built its program


@pytest.mark.parametrize("solver", ["relaxed", "ipopt", "scip", "bonmin", "enumerate"])
def test_a_solver_whose_deadline_has_passed_stops_and_says_so(solver):
    cfg = plan_config_from_dict(load_toml(CONFIGS / "translate.toml"))  # 4 phases x 10 knots: minutes of work
    options = dataclasses.replace(cfg.solver, name=solver, time_limit=PAST,
                                  enumerate=dataclasses.replace(cfg.solver.enumerate, workers=1))
    plan = run_solver(dataclasses.replace(cfg, solver=options))
    assert plan.status in ("time_limit", "no_solution")
    assert "limit" in plan.solver.message


def test_deadline_ipopt_caps_each_call_by_the_time_left_and_rebuilds_at_most_once_per_slack():
    built = []
    ipopt = DeadlineIpopt(lambda wall: built.append(wall) or len(built), deadline=time.time() + 10, slack=0.2, cap=4)
    assert ipopt.solver() == 1 and built == [4]  # the cap is below the time left
    assert ipopt.solver() == 1 and ipopt.capped() is False  # reused
    ipopt.deadline = time.time() + 2  # as if 8 s had passed
    assert ipopt.capped() and ipopt.solver() == 2 and 1.9 < built[-1] <= 2
    assert ipopt.solver() == 2  # within the slack: reused
    ipopt.deadline = time.time() - 0.1
    assert ipopt.solver() is None


def _raise_invalid_options(*args):
    raise RuntimeError("Invalid options were detected by BONMIN.")


def test_a_crash_inside_a_solvers_child_process_comes_back_as_an_error_result():
    from cheetah_jax.solvers.child import solve_before
    from cheetah_jax.solvers.status import PlanStatus

    out = solve_before(_raise_invalid_options, (), time.time() + 30.0, 1.0, lambda: None, start_given=False)
    assert out.status is PlanStatus.ERROR and "Invalid options" in out.error and "RuntimeError" in out.traceback


def test_a_child_past_its_deadline_is_stopped_and_says_so():
    from cheetah_jax.solvers.child import solve_before

    # the deadline is already past: the child, asleep for 10 minutes, must be killed (a join without the kill hangs)
    out = solve_before(time.sleep, (600.0,), time.time() - 1.0, 0.0, lambda: "timed out", start_given=False)
    assert out == "timed out"
