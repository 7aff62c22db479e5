"""The relaxed planner as a registered solver ("relaxed"): see :mod:`cheetah_jax.relaxed`.

Runs in float64 (the verifier's tolerance is 1e-5 on scaled rows; float32 polish stalls near 1e-4).
Status FEASIBLE only when a candidate passes the verifier; otherwise NO_SOLUTION with what failed.
"""

from __future__ import annotations

import jax

from cheetah_jax.program import Problem
from cheetah_jax.relaxed import search
from cheetah_jax.solvers import SolverOutput
from cheetah_jax.status import Status


def solve(problem: Problem, cfg, start=None) -> SolverOutput:
    options = cfg.solver.relaxed
    with jax.enable_x64(True):
        best, report = search.plan(cfg, problem, options, cfg.solver.seed,
                                   None if start is None else start.variables)
    info = {"guarantee": "local (gradient methods on a relaxation); feasibility certified by the verifier",
            "options": {"inner": options.inner, "starts": options.starts}, **report}
    if best is None:
        closest = min(report["starts"], key=lambda r: r["max_violation"])
        info["failure"] = (f"none of {options.starts} starts verified; the closest (start {closest['start']}) "
                           f"violates {', '.join(closest['failed_groups'])} by up to {closest['max_violation']:.2e}: "
                           "try more starts (solver.relaxed.starts), more iterations, or another seed")
        return SolverOutput(None, Status.NO_SOLUTION, None, info)
    return SolverOutput(best.variables, Status.FEASIBLE, best.objective, info)
