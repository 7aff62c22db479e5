"""A hand-chosen contact schedule ("fixed_schedule"): the program with its contact bits pinned, solved by Ipopt or
by our JAX interior point (``[solver.fixed_schedule] backend``).

With ``s`` the schedule ``[solver.fixed_schedule] schedule`` (letters per phase, :mod:`cheetah_jax.program.schedule`)
the solver solves the continuous program

    min_z f(z)   s.t.   g(z) in [lbg, ubg],  l(s) <= z <= u(s)

from ``initial_guess(problem, s)``: one row of the enumeration's table (on foothold terrain each stance takes the
region nearest to it, :func:`~cheetah_jax.program.nearest_stones.with_nearest_regions`). It answers what a given gait
costs, and makes gaits that the planners' cost does not choose (a bound, ``"H.F."``) for the Brax demonstrations. Local:
the plan is optimal only among nearby plans with the same schedule. Ipopt's ``max_wall_time`` is the time left
of ``solver.time_limit``; a solve it cut says ``time_limit`` with its point if certified, else ``no_solution``,
with a message naming the limit. The JAX backend
(:mod:`cheetah_jax.relaxed.second_order.fixed_contact`) is bounded by its iteration limit once started, and reports its
compile time apart. As in the enumeration, the point a solve ends at is a plan when the verifier certifies it,
whatever the solver's status (which the message and ``details`` keep).
"""

from __future__ import annotations

import time

from cheetah_jax import program
from cheetah_jax.solvers import nlp as casadi_nlp
from cheetah_jax.solvers.output import SolverOutput, ignored_start
from cheetah_jax.solvers.status import PlanStatus

GUARANTEE = {"ipopt": "local (Ipopt) for the fixed contact schedule; no claim about other schedules",
             "jax": "local (JAX interior point) for the fixed contact schedule; no claim about other schedules"}


def solve(problem: program.Problem, options, start: program.Variables | None, tol: float) -> SolverOutput:
    """One NLP solve; a point the solver did not call converged is kept if the verifier certifies it at ``tol``."""
    label = options.fixed_schedule.schedule
    schedule = program.nearest_stones.with_nearest_regions(problem, program.parse_sequence(label))
    start_use = ignored_start(start is not None, "the solve starts from the schedule's deterministic initial guess")
    if options.fixed_schedule.backend == "jax":
        return _solve_with_jax(problem, options, label, schedule, start_use, tol)
    started = time.perf_counter()
    nlp = casadi_nlp.build_nlp(problem)
    wall = max(options.time_limit - (time.perf_counter() - started), 1e-3)  # the NLP's build counts too
    solver = casadi_nlp.configured_ipopt(nlp, options.ipopt, max_wall_time=wall)
    result = casadi_nlp.solve_fixed_contacts(solver, nlp, problem, program.variable_bounds(problem), schedule)
    common = dict(start=start_use, guarantee=GUARANTEE["ipopt"],
                  details={"schedule": label, "return_status": result.return_status, "iterations": result.iterations})
    if result.success:
        return SolverOutput(result.variables, PlanStatus.FEASIBLE, result.objective, **common)
    if result.return_status == "Maximum_WallTime_Exceeded":
        return _unconverged(problem, result.variables, result.objective, tol, PlanStatus.TIME_LIMIT, common,
                            f"time limit of {options.time_limit:g} s hit before Ipopt converged for schedule "
                            f"'{label}'", "raise solver.time_limit")
    return _unconverged(problem, result.variables, result.objective, tol, PlanStatus.FEASIBLE, common,
                        f"Ipopt: {result.return_status} for schedule '{label}'", NOT_FITTING)


NOT_FITTING = ("the schedule may not fit the task (try another schedule, or solver enumerate to see which schedules "
               "are feasible)")


def _unconverged(problem, variables, cost: float, tol: float, status: PlanStatus, common: dict, why: str,
                 fix: str) -> SolverOutput:
    """The plan of a solve that did not converge: its point if the verifier certifies it, else no plan and ``fix``."""
    from cheetah_jax.verify import verify_variables

    if verify_variables(problem, variables, tol).ok:
        return SolverOutput(variables, status, cost, **common,
                            message=f"{why}; the point it stopped at is certified, so it is the plan (not shown to be "
                                    "locally optimal)")
    return SolverOutput(None, PlanStatus.NO_SOLUTION, None, **common, message=f"{why}: {fix}")


def _solve_with_jax(problem: program.Problem, options, label: str, schedule, start_use, tol: float) -> SolverOutput:
    import jax

    from cheetah_jax.optim.solution import OptimStatus
    from cheetah_jax.relaxed.second_order import fixed_contact as fc

    with jax.enable_x64(True):
        fcp = fc.fixed_contact_program(problem)
        run = fc.solve_until(fcp, problem, [schedule], time.time() + options.time_limit, chunk=1)
    common = dict(start=start_use, guarantee=GUARANTEE["jax"], compile_time_s=run.compile_time_s)
    result = run.results[0]
    if result is None:
        return SolverOutput(None, PlanStatus.NO_SOLUTION, None, **common, details={"schedule": label},
                            message=f"time limit of {options.time_limit:g} s spent building and compiling the "
                                    "program: raise solver.time_limit (a second run loads the compiled program "
                                    "from the cache)")
    status = OptimStatus(int(result.status[0]))
    details = {"schedule": label, "backend": "jax", "optim_status": status.name.lower(),
               "iterations": int(result.iterations[0]), "solve_only_time_s": run.solve_time_s}
    common["details"] = details
    if status is not OptimStatus.CONVERGED:
        return _unconverged(problem, result.variables[0], float(result.cost[0]), tol, PlanStatus.FEASIBLE, common,
                            f"JAX interior point for schedule '{label}': {status.message}", NOT_FITTING)
    return SolverOutput(result.variables[0], PlanStatus.FEASIBLE, float(result.cost[0]), **common)
