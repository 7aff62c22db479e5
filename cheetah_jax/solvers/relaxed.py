"""The relaxed planner as a registered solver ("relaxed"): see :mod:`cheetah_jax.relaxed`.

Runs in float64 (the verifier's tolerance is 1e-5 on scaled rows; float32 polish stalls near 1e-4).
Status FEASIBLE only when a candidate passes the verifier; otherwise NO_SOLUTION with what failed.
"""

from __future__ import annotations

import jax

from cheetah_jax.program import Problem, Variables
from cheetah_jax.relaxed import search
from cheetah_jax.solvers.output import SolverOutput, StartUse
from cheetah_jax.solvers.status import PlanStatus

GUARANTEE = "local (gradient methods on a relaxation); feasibility certified by the verifier"


def solve(problem: Problem, options, start: Variables | None, tol: float) -> SolverOutput:
    relaxed = options.relaxed
    with jax.enable_x64(True):
        best, report = search.plan(problem, relaxed, options.seed, start, tol)
    compile_time = report.pop("compile_time_s")
    common = dict(
        start=StartUse(True, accepted=True, mode=search.START_MODE) if start is not None else StartUse(False),
        guarantee=GUARANTEE, compile_time_s=compile_time,
        details={"options": {"inner": relaxed.inner, "starts": relaxed.starts}, **report})
    if best is None:
        closest = min(report["starts"], key=lambda r: r["max_violation"])
        return SolverOutput(
            None, PlanStatus.NO_SOLUTION, None, **common,
            message=f"none of {relaxed.starts} starts verified; the closest (start {closest['start']}) violates "
                    f"{', '.join(closest['failed_groups'])} by up to {closest['max_violation']:.2e}: try more starts "
                    "(solver.relaxed.starts), more iterations, or another seed")
    return SolverOutput(best.variables, PlanStatus.FEASIBLE, best.objective, **common)
