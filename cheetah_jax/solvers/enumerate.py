"""Enumeration: every per-phase contact sequence, each solved as a continuous NLP by Ipopt.

With contact bits per phase there are ``4^P`` sequences ``s in {0,1}^(P x 2)``. For each, the contact entries
are pinned to ``s`` (``with_fixed_contacts``) and the remaining continuous program

    min_z f(z)   s.t.   g(z) in [lbg, ubg],  l(s) <= z <= u(s)

is solved by Ipopt from the deterministic guess ``initial_guess(problem, s)``; every plan Ipopt calls converged is
re-checked by the verifier. The best verified plan is exact over the discrete choices but only locally optimal
over the continuous ones (Ipopt is a local method on a nonconvex program), which ``info["guarantee"]`` says.
No sequence is skipped silently: every one has a row in ``info["table"]``, including those the time limit cut.
Sequences run in parallel processes, each process building the NLP and its Ipopt solver once.
"""

from __future__ import annotations

import concurrent.futures
import itertools
import multiprocessing
import os
import time
from typing import Any

import numpy as np

from cheetah_jax import program
from cheetah_jax.config import ConfigError
from cheetah_jax.solvers.diagnose import infeasibility_message
from cheetah_jax.status import Status

GUARANTEE = "exact over contact sequences; each fixed-contact NLP local (Ipopt)"

SKIPPED = "skipped (time limit)"
ERROR_PREFIX = "error: "

def all_schedules(n_phases: int) -> list[np.ndarray]:
    """The ``4^P`` contact schedules, each a ``(P, 2)`` 0/1 array, in a fixed order."""
    return [np.array(bits, dtype=float).reshape(n_phases, 2) for bits in itertools.product((1, 0), repeat=2 * n_phases)]


def check_enumerable(problem: program.Problem, max_sequences: int) -> int:
    """The number of sequences; a :class:`ConfigError` naming the fix when enumeration is not the tool."""
    if problem.contact_per != "phase":
        raise ConfigError(
            "solver 'enumerate' needs grid.contact_per = 'phase': with per-knot contact bits there are "
            f"4^{problem.n_knots} sequences; use solver scip or bonmin, or set grid.contact_per = 'phase'")
    count = 4 ** problem.n_phases
    if count > max_sequences:
        raise ConfigError(
            f"grid.phases = {problem.n_phases} gives {count} contact sequences, more than "
            f"solver.enumerate.max_sequences = {max_sequences}: lower grid.phases or raise the limit")
    return count


def solve(problem: program.Problem, cfg, start=None):
    from cheetah_jax.config import config_to_dict
    from cheetah_jax.solvers import SolverOutput
    from tqdm import tqdm

    options = cfg.solver.enumerate
    count = check_enumerable(problem, options.max_sequences)
    schedules = all_schedules(problem.n_phases)
    workers = min(options.workers or os.cpu_count() or 1, count)
    deadline = time.time() + cfg.solver.time_limit
    rows: list[dict[str, Any] | None] = [None] * count
    solutions: dict[int, np.ndarray] = {}
    info: dict[str, Any] = {"guarantee": GUARANTEE, "n_sequences": count, "workers": workers,
                            "start": {"given": start is not None, "accepted": False,
                                      "reason": "every sequence starts from its deterministic initial guess"}}
    context = multiprocessing.get_context("spawn")  # fork is unsafe once JAX's threads run
    with concurrent.futures.ProcessPoolExecutor(workers, mp_context=context, initializer=_start_worker,
                                                initargs=(config_to_dict(cfg), options)) as pool:
        futures = {pool.submit(_solve_sequence, i, s, deadline): i for i, s in enumerate(schedules)}
        for future in tqdm(concurrent.futures.as_completed(futures), total=count, desc="enumerate", unit="seq",
                           leave=False):
            index = futures[future]
            try:
                rows[index], z = future.result()
            except Exception as exc:  # one sequence's crash (or a dead worker) costs only its own rows
                rows[index], z = _row(schedules[index], f"{ERROR_PREFIX}{type(exc).__name__}: {exc}"), None
            if z is not None:
                solutions[index] = z
    info["table"] = rows
    info |= _summary(rows)
    if not solutions:
        status = _no_plan_status(rows)
        if status is Status.INFEASIBLE:
            info["message"] = infeasibility_message(problem, local=True)
        return SolverOutput(None, status, None, info)
    best = min(solutions, key=lambda i: rows[i]["cost"])
    info |= {"best_sequence": rows[best]["sequence"], "best_index": best}
    status = Status.FEASIBLE if info["n_skipped"] == 0 else Status.TIME_LIMIT
    variables = program.Layout(problem).unflatten(solutions[best])
    return SolverOutput(variables, status, rows[best]["cost"], info)


def _row(schedule: np.ndarray, status: str, **values) -> dict[str, Any]:
    row = {"sequence": program.sequence_label(schedule), "contact": np.asarray(schedule).tolist(), "status": status,
           "converged": False, "cost": None, "time_s": 0.0, "iterations": 0, "verified": False,
           "max_violation": None}
    return row | values


def _summary(rows: list[dict[str, Any]]) -> dict[str, int]:
    return {"n_converged": sum(r["converged"] for r in rows), "n_verified": sum(r["verified"] for r in rows),
            "n_skipped": sum(r["status"] == SKIPPED for r in rows),
            "n_errors": sum(r["status"].startswith(ERROR_PREFIX) for r in rows)}


def _no_plan_status(rows: list[dict[str, Any]]) -> Status:
    if any(r["status"].startswith(ERROR_PREFIX) for r in rows):
        return Status.ERROR
    if all(r["status"] == "Infeasible_Problem_Detected" for r in rows):
        return Status.INFEASIBLE  # Ipopt's local verdict on every sequence
    return Status.NO_SOLUTION


# ------------------------------------------------------------------------------------------ worker processes
_WORKER: dict[str, Any] = {}


def _start_worker(config: dict[str, Any], options) -> None:
    """Build the problem, its NLP and one Ipopt solver per process (reused for every sequence)."""
    from cheetah_jax.config import plan_config_from_dict
    from cheetah_jax.solvers import nlp

    cfg = plan_config_from_dict(config)
    problem = program.Problem.from_config(cfg)
    problem_nlp = nlp.build_nlp(problem)
    _WORKER.update(cfg=cfg, problem=problem, nlp=problem_nlp,
                   solver=nlp.ipopt(problem_nlp, {"ipopt.max_iter": options.max_iter,
                                                  "ipopt.max_wall_time": options.max_seconds}),
                   bounds=program.variable_bounds(problem))


def _solve_sequence(index: int, schedule: np.ndarray, deadline: float) -> tuple[dict[str, Any], np.ndarray | None]:
    """Solve one fixed-contact NLP and verify its result; returns the table row and the solution if verified."""
    from cheetah_jax.plan import make_plan
    from cheetah_jax.solvers import nlp
    from cheetah_jax.verify import verify

    if time.time() > deadline:
        return _row(schedule, SKIPPED), None
    problem, problem_nlp = _WORKER["problem"], _WORKER["nlp"]
    result = nlp.solve_fixed_contacts(_WORKER["solver"], problem_nlp, problem, _WORKER["bounds"], schedule)
    check = verify(make_plan(_WORKER["cfg"], result.variables, Status.FEASIBLE.value, result.objective, {}))
    row = _row(schedule, result.return_status, converged=result.success,
               cost=result.objective if result.success else None, time_s=round(result.solve_time_s, 4),
               iterations=result.iterations, verified=bool(result.success and check.ok),
               max_violation=check.max_violation)
    return row, (result.z if row["verified"] else None)
