"""The Ipopt peer ("ipopt"): the relaxed planner's program, homotopy and schedule search, solved by Ipopt.

Same NLP (:func:`cheetah_jax.solvers.nlp.build_nlp`, contacts continuous in [0, 1], penalty weight ``p`` on
``sum c (1 - c)``), same starts (:func:`cheetah_jax.relaxed.search.prepare`, same seed), same penalty
schedule ``[solver.relaxed] penalty_start .. penalty_end`` over ``penalty_stages``, each stage warm-started from
the last. Then the relaxed planner's schedule search (:func:`~cheetah_jax.relaxed.second_order.schedule_search.search`:
every start's rounding at 1/2 and its cheapest flips, priced by the relaxation's multipliers, then the one-flip
local search around the best certified schedule), its fixed-contact NLPs solved by Ipopt
(:class:`~cheetah_jax.solvers.ipopt_schedules.IpoptSchedules`: at most ``search_iterations`` Ipopt iterations
each, the JAX search's limit, with its early infeasibility stop (``[solver.ipopt] stall_window``); on foothold
terrain a schedule's stones in the order of the relaxation's region bits, then the nearest) and every plan
checked by the verifier. The best verified plan wins. A rounding alone is not enough: a contact bit that a
large penalty leaves at 0.07 is held there by a row (the foot carries a little force), and its rounding to 0 can
be infeasible (the tiny task's rounding ``HD``; its best schedule is ``DH``).

Everything runs under ``solver.time_limit``: each Ipopt call gets the time left as its ``max_wall_time``
(:class:`~cheetah_jax.solvers.nlp.DeadlineIpopt`), so the solve ends within the limit plus
:func:`~cheetah_jax.solvers.nlp.deadline_slack`; the search starts from the starts whose homotopy finished, and a
solve the limit cut says ``time_limit`` (with the best plan certified by then) or ``no_solution`` with a message
naming the limit. The relaxed planner's optional complementarity term is not in this NLP, so the comparison is
like for like only with ``solver.relaxed.complementarity = 0`` (the default).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from cheetah_jax import program
from cheetah_jax.relaxed.first_order import homotopy
from cheetah_jax.relaxed import search
from cheetah_jax.relaxed.second_order import schedule_search
from cheetah_jax.solvers import ipopt_schedules, nlp as casadi_nlp
from cheetah_jax.solvers.output import SolverOutput, StartUse
from cheetah_jax.solvers.status import PlanStatus

GUARANTEE = ("local (Ipopt on the relaxation, then on the fixed-contact programs of a local schedule search); "
             "certified by the verifier")


def solve(problem: program.Problem, options, start: program.Variables | None, tol: float) -> SolverOutput:
    deadline = time.time() + options.time_limit
    relaxed = options.relaxed
    nlp = casadi_nlp.build_nlp(problem)
    slack = casadi_nlp.deadline_slack(options.time_limit)
    ipopt = casadi_nlp.DeadlineIpopt(lambda wall: casadi_nlp.configured_ipopt(nlp, options.ipopt, max_wall_time=wall),
                                     deadline, slack)
    search_ipopt = dataclasses.replace(options.ipopt, max_iter=relaxed.search_iterations)  # as the JAX search's
    stall = ipopt_schedules.StallStop(nlp, options.ipopt.stall_decrease)  # the early stop, as the JAX search's
    fixed = casadi_nlp.DeadlineIpopt(lambda wall: casadi_nlp.configured_ipopt(nlp, search_ipopt, max_wall_time=wall,
                                                                              iteration_callback=stall),
                                     deadline, slack)
    prices = ipopt_schedules.contact_price_function(nlp)
    prepared = search.prepare(problem, relaxed, options.seed, start)
    weights = homotopy.penalty_schedule(relaxed.penalty_start, relaxed.penalty_end, relaxed.penalty_stages)
    rows, ends = homotopies(problem, nlp, ipopt, prices, [np.asarray(prepared.scale.to_z(u)) for u in prepared.starts],
                            weights)
    contacts, gradients, regions = (np.stack(part) for part in zip(*ends)) if ends else (None, None, None)
    solves = ipopt_schedules.IpoptSchedules(problem, nlp, fixed, prices, tol, relaxed.search_stones,
                                            regions.mean(axis=0) if ends and problem.n_regions else None,
                                            stall=stall, stall_window=options.ipopt.stall_window)
    found = schedule_search.search(problem, contacts, gradients, relaxed, tol, deadline, solves) if ends else None
    cut = len(rows) < len(prepared.starts) or found is None or found.cut
    best = None if found is None else found.best
    start_use = StartUse(True, accepted=True, mode=search.START_MODE) if start is not None else StartUse(False)
    schedules = [] if found is None else found.rows
    common = dict(start=start_use, guarantee=GUARANTEE,
                  details={"starts": rows, "starts_run": len(rows), "schedules": schedules,
                           "certified": sum(r["verified"] for r in schedules),
                           "best_schedule": None if best is None else schedules[best]["schedule"],
                           "one_flip_optimal": bool(found and found.one_flip_optimal)})
    limit = (f"time limit of {options.time_limit:g} s hit after {len(rows)} of {len(prepared.starts)} starts' "
             f"homotopy and {len(schedules)} schedules" if cut else None)
    if best is None:
        return SolverOutput(None, PlanStatus.NO_SOLUTION, None, **common,
                            message=f"{limit or f'none of {len(schedules)} schedules verified'}: try more starts "
                                    "(solver.relaxed.starts), another seed, or a longer solver.time_limit")
    return SolverOutput(found.plans[best], PlanStatus.TIME_LIMIT if cut else PlanStatus.FEASIBLE,
                        schedules[best]["objective"], **common, message=limit)


def homotopies(problem: program.Problem, nlp: casadi_nlp.CasadiNlp, ipopt: casadi_nlp.DeadlineIpopt, prices,
               starts: list[np.ndarray], weights: np.ndarray) -> tuple[list[dict], list[tuple]]:
    """The penalty homotopy from every start ``z`` in turn, until the deadline cuts one: a row per finished start and
    its end, ``(contacts, contact prices, region bits)`` in the contact shape (region bits: + (R,))."""
    contact, region = nlp.layout.slices["contact"], nlp.layout.slices["region"]
    shape = problem.contact_shape
    rows, ends = [], []
    for i, z in enumerate(starts):
        tic = time.perf_counter()
        iterations, stage = 0, None
        for weight in weights:
            solver = ipopt.solver()
            stage = None if solver is None else casadi_nlp.solve(solver, nlp, nlp.layout.unflatten(z),
                                                                 penalty=float(weight))
            if stage is None or stage.return_status == "Maximum_WallTime_Exceeded":
                return rows, ends
            z, iterations = stage.z, iterations + stage.iterations
        c = z[contact].reshape(shape)
        ends.append((c, ipopt_schedules.contact_prices(prices, z, stage.lam_g).reshape(shape),
                     z[region].reshape(shape + (problem.n_regions,))))
        rows.append({"start": i, "ipopt_status": stage.return_status, "iterations": iterations,
                     "time_s": time.perf_counter() - tic, "final_non_integrality": float(np.sum(c * (1 - c))),
                     "rounding": program.sequence_label(c >= 0.5)})
    return rows, ends
