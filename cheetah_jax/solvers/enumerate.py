"""Enumeration: every per-phase contact sequence, each solved as a continuous NLP (Ipopt, or our JAX interior point).

With contact bits per phase there are ``4^P`` sequences ``s in {0,1}^(P x 2)``; on foothold terrain each comes
with every choice of region for its stance runs that the bounds allow (an exact pruning,
:func:`cheetah_jax.program.footholds.region_choices`, nearest stones first), the region part of the schedule.
They are solved in the order of :func:`cheetah_jax.program.gaits.likely_first` (the textbook gaits and their
nearest neighbours first), which changes which plans a time limit leaves unsolved, not the best of a finished run.
For each, the contact and region entries are pinned to ``s`` (``with_fixed_contacts``) and the remaining
continuous program

    min_z f(z)   s.t.   g(z) in [lbg, ubg],  l(s) <= z <= u(s)

is solved from the deterministic guess ``initial_guess(problem, s)``, and every point the NLP solver ends at is
checked by the verifier: a certified point is a plan whatever the solver's status says (on the stairs task the
JAX interior point ended ``infeasible`` on the best schedule, its line search stalled at a violation of 1.7e-8
against its own tolerance of 1e-8, at Ipopt's optimal cost), and the ``converged`` column says which plans the
solver also called converged. The best verified plan is exact over the discrete choices but only locally optimal
over the continuous ones (Ipopt is a local method on a nonconvex program), which the ``guarantee`` says.
No sequence is skipped silently: every one has a row in ``details["table"]``, including those the time limit cut.
``solver.time_limit`` bounds the whole solve: no sequence starts after the deadline, and each Ipopt call's
``max_wall_time`` is ``max_seconds`` or the time left, whichever is less
(:class:`~cheetah_jax.solvers.nlp.DeadlineIpopt`), so the solve ends within the limit plus :func:`~cheetah_jax.solvers.nlp.deadline_slack` and the pool's shutdown;
a solve the limit cut says ``time_limit`` (best plan so far) or ``no_solution`` with a message naming the limit.
With ``backend = "ipopt"`` sequences run in parallel processes; each gets the (picklable) problem and builds its
NLP once. With ``backend = "jax"`` every sequence goes through :func:`cheetah_jax.relaxed.second_order.fixed_contact.solve_until`:
one compiled interior point, batches of ``batch`` sequences, no batch started after the deadline (a batch runs to
its end, so the limit is kept to within one batch); a JAX row's ``time_s`` is its batch's time over the batch size.
"""

from __future__ import annotations

import concurrent.futures
import itertools
import multiprocessing
import os
import time
from typing import Any

import numpy as np

from cheetah_jax import phases, program, threads
from cheetah_jax.lifetime import end_with_parent
from cheetah_jax.solvers import nlp
from cheetah_jax.solvers.diagnose import infeasibility_message
from cheetah_jax.solvers.output import SolverOutput, ignored_start
from cheetah_jax.solvers.status import PlanStatus

GUARANTEE = {"ipopt": "exact over contact sequences; each fixed-contact NLP local (Ipopt)",
             "jax": "exact over contact sequences; each fixed-contact NLP local (JAX interior point)"}

SKIPPED = "skipped (time limit)"
CUT = "cut (time limit)"
ERROR_PREFIX = "error: "


def all_schedules(n_phases: int) -> list[np.ndarray]:
    """The ``4^P`` contact schedules, each a ``(P, 2)`` 0/1 array, in a fixed order."""
    return [np.array(bits, dtype=float).reshape(n_phases, 2) for bits in itertools.product((1, 0), repeat=2 * n_phases)]


def solve(problem: program.Problem, options, start: program.Variables | None, tol: float) -> SolverOutput:
    backend = options.enumerate.backend
    # the config refused per-knot contacts and more than max_sequences contact sequences
    bounds = program.variable_bounds(problem)
    schedules = [schedule for contact in program.gaits.likely_first(problem, all_schedules(problem.n_phases))
                 for schedule in program.footholds.region_choices(problem, contact, *bounds)]
    count = len(schedules)
    deadline = time.time() + options.time_limit
    solve_all = _solve_with_jax if backend == "jax" else _solve_with_ipopt
    rows, solutions, extra, compile_time = solve_all(problem, options, schedules, tol, deadline)
    details: dict[str, Any] = {"n_sequences": count, "backend": backend, **extra, "table": rows, **_summary(rows)}
    start_use = ignored_start(start is not None, "every sequence starts from its deterministic initial guess")
    guarantee = GUARANTEE[backend]
    cut = details["n_skipped"] + details["n_cut"]
    limit = (f"time limit of {options.time_limit:g} s hit: {details['n_cut']} sequences cut, "
             f"{details['n_skipped']} of {count} not started" if cut else None)
    if not solutions:
        status = PlanStatus.NO_SOLUTION if cut else _no_plan_status(rows)
        message = infeasibility_message(problem, local=True) if status is PlanStatus.INFEASIBLE else limit
        return SolverOutput(None, status, None, start=start_use, guarantee=guarantee, message=message,
                            compile_time_s=compile_time, details=details)
    best = min(sorted(solutions), key=lambda i: rows[i]["cost"])  # equal costs: the first sequence, in any run
    details |= {"best_sequence": rows[best]["sequence"], "best_index": best}
    variables = program.Layout(problem).unflatten(solutions[best])
    return SolverOutput(variables, PlanStatus.TIME_LIMIT if cut else PlanStatus.FEASIBLE, rows[best]["cost"],
                        start=start_use, guarantee=guarantee, message=limit, compile_time_s=compile_time,
                        details=details)


def _solve_with_ipopt(problem, options, schedules, tol, deadline):
    """Ipopt on every sequence in worker processes: rows, verified solutions by index, extra details, no compile."""
    from tqdm import tqdm

    count = len(schedules)
    program.variable_bounds(problem)  # a problem whose numbers overflow fails here, not in every worker's start-up
    workers = min(threads.resolve(options.enumerate.workers), count)
    rows: list[dict[str, Any] | None] = [None] * count
    solutions: dict[int, np.ndarray] = {}
    context = multiprocessing.get_context("spawn")  # fork is unsafe once JAX's threads run
    with concurrent.futures.ProcessPoolExecutor(workers, mp_context=context, initializer=_start_worker,
                                                initargs=(os.getpid(), problem, options.enumerate, tol, deadline,
                                                          nlp.deadline_slack(options.time_limit))) as pool:
        futures = {pool.submit(_solve_sequence, i, s): i for i, s in enumerate(schedules)}
        for future in tqdm(concurrent.futures.as_completed(futures), total=count, desc="enumerate", unit="seq",
                           leave=False):
            index = futures[future]
            try:
                rows[index], z = future.result()
            except Exception as exc:  # one sequence's crash (or a dead worker) costs only its own rows
                rows[index], z = _row(problem, schedules[index], f"{ERROR_PREFIX}{type(exc).__name__}: {exc}"), None
            if z is not None:
                solutions[index] = z
    return rows, solutions, {"workers": workers}, None


def _solve_with_jax(problem, options, schedules, tol, deadline):
    """The JAX interior point on every sequence, in compiled batches: rows, verified solutions, extra details,
    compile seconds."""
    import jax
    from tqdm import tqdm

    from cheetah_jax.optim.solution import OptimStatus
    from cheetah_jax.relaxed.second_order import fixed_contact as fc
    from cheetah_jax.verify import verify_variables

    layout = program.Layout(problem)
    rows = [_row(problem, s, SKIPPED) for s in schedules]
    solutions: dict[int, np.ndarray] = {}
    with jax.enable_x64(True), tqdm(total=len(schedules), desc="enumerate (jax)", unit="seq", leave=False) as bar:
        fcp = fc.fixed_contact_program(problem)
        run = fc.solve_until(fcp, problem, schedules, deadline, chunk=options.enumerate.batch,
                             progress=lambda done, total: bar.update(done - bar.n),
                             threads=threads.resolve(options.enumerate.workers))
    solved, started = sum(1 for _ in run.rows()), time.perf_counter()
    for index, result, i in run.rows():
        converged = bool(result.status[i] == OptimStatus.CONVERGED)
        check = verify_variables(problem, result.variables[i], tol)
        rows[index] = _row(problem, schedules[index], OptimStatus(int(result.status[i])).name.lower(),
                           converged=converged,
                           cost=float(result.cost[i]) if converged or check.ok else None,
                           time_s=round(run.solve_time_s / max(solved, 1), 4), iterations=int(result.iterations[i]),
                           verified=check.ok, max_violation=check.max_violation)
        if rows[index]["verified"]:
            solutions[index] = np.asarray(layout.flatten(result.variables[i], np), float)
    phases.record("verification", time.perf_counter() - started, f"{solved} sequences' plans")
    return rows, solutions, {"batch": run.chunk, "batch_time_s": run.solve_time_s}, run.compile_time_s


def _row(problem: program.Problem, schedule: np.ndarray, status: str, **values) -> dict[str, Any]:
    row = {"sequence": program.footholds.label(problem, schedule), "contact": np.asarray(schedule).tolist(),
           "status": status,
           "converged": False, "cost": None, "time_s": 0.0, "iterations": 0, "verified": False,
           "max_violation": None}
    return row | values


def _summary(rows: list[dict[str, Any]]) -> dict[str, int]:
    return {"n_converged": sum(r["converged"] for r in rows), "n_verified": sum(r["verified"] for r in rows),
            "n_skipped": sum(r["status"] == SKIPPED for r in rows), "n_cut": sum(r["status"] == CUT for r in rows),
            "n_errors": sum(r["status"].startswith(ERROR_PREFIX) for r in rows)}


def _no_plan_status(rows: list[dict[str, Any]]) -> PlanStatus:
    if any(r["status"].startswith(ERROR_PREFIX) for r in rows):
        return PlanStatus.ERROR
    if all(r["status"] in ("Infeasible_Problem_Detected", "infeasible") for r in rows):
        return PlanStatus.INFEASIBLE  # the NLP solver's local verdict on every sequence
    return PlanStatus.NO_SOLUTION


# ------------------------------------------------------------------------------------------ worker processes
_WORKER: dict[str, Any] = {}


def _start_worker(parent_pid: int, problem: program.Problem, options, tol: float, deadline: float,
                  slack: float) -> None:
    """Build the problem's NLP once per process, and its Ipopt solvers as the deadline requires."""
    end_with_parent(parent_pid)
    problem_nlp = nlp.build_nlp(problem)
    ipopt = nlp.DeadlineIpopt(lambda wall: nlp.ipopt(problem_nlp, max_iter=options.max_iter, max_wall_time=wall),
                              deadline, slack, cap=options.max_seconds)
    _WORKER.update(problem=problem, nlp=problem_nlp, tol=tol, bounds=program.variable_bounds(problem), ipopt=ipopt)


def _solve_sequence(index: int, schedule: np.ndarray) -> tuple[dict[str, Any], np.ndarray | None]:
    """Solve one fixed-contact NLP and verify where it ended; returns the table row and the solution if verified."""
    from cheetah_jax.verify import verify_variables

    ipopt, problem = _WORKER["ipopt"], _WORKER["problem"]
    capped, solver = ipopt.capped(), ipopt.solver()
    if solver is None:
        return _row(problem, schedule, SKIPPED), None
    problem_nlp = _WORKER["nlp"]
    result = nlp.solve_fixed_contacts(solver, problem_nlp, problem, _WORKER["bounds"], schedule)
    check = verify_variables(problem, result.variables, _WORKER["tol"])
    cut = capped and result.return_status == "Maximum_WallTime_Exceeded"
    row = _row(problem, schedule, CUT if cut else result.return_status, converged=result.success,
               cost=result.objective if result.success or check.ok else None, time_s=round(result.solve_time_s, 4),
               iterations=result.iterations, verified=bool(check.ok), max_violation=check.max_violation)
    return row, (result.z if row["verified"] else None)
