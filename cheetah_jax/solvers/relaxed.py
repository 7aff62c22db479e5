"""The relaxed planner as a registered solver ("relaxed"): see :mod:`cheetah_jax.relaxed`.

Runs in float64 (the verifier's tolerance is 1e-5 on scaled rows; float32 polish stalls near 1e-4).
Status FEASIBLE only when a candidate passes the verifier; otherwise NO_SOLUTION with what failed.

Time limit: the Newton pipeline checks the deadline between homotopy stages and between search rounds and
returns the best plan certified by then (``time_limit``). A compiled call cannot be stopped inside, and the
first-order pipeline is one call for the whole batch, so the planner runs in a child process
(:mod:`cheetah_jax.solvers.child`) killed at ``solver.time_limit`` + :func:`~cheetah_jax.solvers.nlp.deadline_slack`;
a killed solve says ``no_solution`` with a message naming the limit (the compile counts: a second process loads
it from the compilation cache). What a child cannot save is a first compile, seconds to minutes; once a child
has run a Newton solve to its end, its programs are saved (:func:`~cheetah_jax.compilation.mark_programs_ready`,
keyed by the structure and ``[solver.relaxed]``), and later solves of that key run in this process: every step
left is a program load or a compiled call bounded by its iteration limit, between deadline checks, and the
child's start and imports (seconds) are saved.
"""

from __future__ import annotations

import time

import jax

from cheetah_jax import phases
from cheetah_jax.compilation import enable_compilation_cache, mark_programs_ready, programs_ready
from cheetah_jax.program import Problem, Variables
from cheetah_jax.relaxed import search
from cheetah_jax.solvers.child import solve_before
from cheetah_jax.solvers.nlp import deadline_slack
from cheetah_jax.solvers.output import SolverOutput, StartUse
from cheetah_jax.solvers.status import PlanStatus

GUARANTEE = "local (gradient methods on a relaxation); feasibility certified by the verifier"


def programs_key(problem: Problem, options) -> tuple:
    """What the relaxed planner's compiled programs depend on: the structure and ``[solver.relaxed]``."""
    return ("relaxed planner", problem.structure, options.relaxed)


def solve(problem: Problem, options, start: Variables | None, tol: float) -> SolverOutput:
    deadline = time.time() + options.time_limit
    if options.relaxed.inner == "newton" and programs_ready(programs_key(problem, options)):
        phases.event("solve process", where="this process", why="its programs are saved")
        return _solve_here(problem, options, start, tol, deadline)
    return solve_before(
        _solve_in_child, (problem, options, start, tol, deadline), deadline, deadline_slack(options.time_limit),
        lambda: SolverOutput(
            None, PlanStatus.NO_SOLUTION, None, start=_start_use(start), guarantee=GUARANTEE,
            message=f"time limit of {options.time_limit:g} s hit: the relaxed planner's compiled batch was still "
                    "running and was stopped (raise solver.time_limit, or lower solver.relaxed.starts)"),
        start is not None)


def _start_use(start: Variables | None) -> StartUse:
    return StartUse(True, accepted=True, mode=search.START_MODE) if start is not None else StartUse(False)


def _solve_in_child(problem: Problem, options, start: Variables | None, tol: float, deadline: float
                    ) -> SolverOutput:
    enable_compilation_cache()  # this runs in a fresh process: the cache folder comes from the environment
    out = _solve_here(problem, options, start, tol, deadline)
    if options.relaxed.inner == "newton" and not out.details.get("cut", True):
        mark_programs_ready(programs_key(problem, options))  # every stage and the search ran: all compiled
    return out


def _solve_here(problem: Problem, options, start: Variables | None, tol: float, deadline: float) -> SolverOutput:
    relaxed = options.relaxed
    with jax.enable_x64(True):
        best, report = search.plan(problem, relaxed, options.seed, start, tol, deadline)
    compile_time = report.pop("compile_time_s")
    common = dict(
        start=_start_use(start), guarantee=GUARANTEE, compile_time_s=compile_time,
        details={"options": {"inner": relaxed.inner, "continuation": relaxed.continuation,
                             "starts": relaxed.starts}, **report})
    limit = f"time limit of {options.time_limit:g} s hit" if report["cut"] else None
    if best is None:
        candidates = report.get("schedules", report.get("starts", []))
        if not candidates:
            return SolverOutput(None, PlanStatus.NO_SOLUTION, None, **common,
                                message=f"{limit} before any candidate was solved ({compile_time:.0f} s of it "
                                        "compiling): raise solver.time_limit (a second run loads the compiled "
                                        "programs from the cache)")
        closest = min(candidates, key=lambda r: r["max_violation"])
        return SolverOutput(
            None, PlanStatus.NO_SOLUTION, None, **common,
            message=f"{limit + ': ' if limit else ''}none of {len(candidates)} candidates verified; the closest "
                    f"violates {', '.join(closest['failed_groups'])} by up to {closest['max_violation']:.2e}: try "
                    "more starts (solver.relaxed.starts), a wider schedule search (solver.relaxed.search_width), "
                    "or another seed")
    return SolverOutput(best.variables, PlanStatus.TIME_LIMIT if limit else PlanStatus.FEASIBLE, best.objective,
                        **common, message=limit)
