"""The Ipopt peer ("ipopt"): the relaxed program and homotopy of the relaxed planner, solved by Ipopt.

Same NLP (:func:`cheetah_jax.solvers.nlp.build_nlp`, contacts continuous in [0, 1], penalty weight ``p`` on
``sum c (1 - c)``), same starts (:func:`cheetah_jax.relaxed.search.prepare`, same seed), same penalty
schedule ``[solver.relaxed] penalty_start .. penalty_end`` over ``penalty_stages``, each stage warm-started from
the last; then contacts rounded at 1/2 and pinned, the continuous program polished by Ipopt with ``p = 0``, and
every candidate checked by the verifier. The best verified candidate wins. Starts run one after the other
under ``solver.time_limit``: each Ipopt call gets the time left as its ``max_wall_time``
(:class:`~cheetah_jax.solvers.nlp.DeadlineIpopt`), so the solve ends within the limit plus
:func:`~cheetah_jax.solvers.nlp.deadline_slack`, and a solve the limit cut says ``time_limit`` (with the best plan
certified by then) or ``no_solution`` with a message naming the limit. The relaxed planner's optional
complementarity term is not in this NLP, so the comparison is like for like only with
``solver.relaxed.complementarity = 0`` (the default).
"""

from __future__ import annotations

import time

import numpy as np

from cheetah_jax import program
from cheetah_jax.relaxed.first_order import homotopy
from cheetah_jax.relaxed import search
from cheetah_jax.solvers import nlp as casadi_nlp
from cheetah_jax.solvers.output import SolverOutput, StartUse
from cheetah_jax.solvers.status import PlanStatus
from cheetah_jax.verify import verify_variables

GUARANTEE = "local (Ipopt on the relaxation, then on the rounded program); certified by the verifier"


def solve(problem: program.Problem, options, start: program.Variables | None, tol: float) -> SolverOutput:
    deadline = time.time() + options.time_limit
    relaxed = options.relaxed
    nlp = casadi_nlp.build_nlp(problem)
    ipopt = casadi_nlp.DeadlineIpopt(lambda wall: casadi_nlp.configured_ipopt(nlp, options.ipopt, max_wall_time=wall),
                                     deadline, casadi_nlp.deadline_slack(options.time_limit))
    prepared = search.prepare(problem, relaxed, options.seed, start)
    weights = homotopy.penalty_schedule(relaxed.penalty_start, relaxed.penalty_end, relaxed.penalty_stages)
    contact = np.asarray(nlp.discrete)  # the contact bits and the foothold region bits, rounded alike

    def run(z, **bounds):  # one Ipopt call, or None when the time limit stopped it (or left no time to start it)
        solver = ipopt.solver()
        result = None if solver is None else casadi_nlp.solve(solver, nlp, nlp.layout.unflatten(z), **bounds)
        return None if result is None or result.return_status == "Maximum_WallTime_Exceeded" else result

    rows, best, cut = [], None, False
    for i, u in enumerate(prepared.starts):
        tic = time.perf_counter()
        z, iterations = np.asarray(prepared.scale.to_z(u)), 0
        for weight in weights:
            stage = run(z, penalty=float(weight))
            if stage is None:
                break
            z, iterations = stage.z, iterations + stage.iterations
        else:
            relaxed_contacts = z[contact].copy()
            lbx, ubx = nlp.lbx.copy(), nlp.ubx.copy()
            lbx[contact] = ubx[contact] = np.where(relaxed_contacts >= 0.5, 1.0, 0.0)
            polished = run(z, lbx=lbx, ubx=ubx)
        if stage is None or polished is None:
            cut = True
            break
        check = verify_variables(problem, polished.variables, tol)
        rows.append({"start": i, "objective": polished.objective, "verified": check.ok,
                     "max_violation": check.max_violation, "ipopt_status": polished.return_status,
                     "iterations": iterations + polished.iterations, "time_s": time.perf_counter() - tic,
                     "final_non_integrality": float(np.sum(relaxed_contacts * (1 - relaxed_contacts))),
                     "contacts": np.asarray(polished.variables.contact).T.astype(int).tolist()})
        if check.ok and (best is None or polished.objective < best.objective):
            best = polished
    start_use = StartUse(True, accepted=True, mode=search.START_MODE) if start is not None else StartUse(False)
    common = dict(start=start_use, guarantee=GUARANTEE,
                  details={"starts": rows, "certified": sum(r["verified"] for r in rows), "starts_run": len(rows)})
    limit = (f"time limit of {options.time_limit:g} s hit after {len(rows)} of {len(prepared.starts)} starts"
             if cut else None)
    if best is None:
        return SolverOutput(None, PlanStatus.NO_SOLUTION, None, **common,
                            message=f"{limit or f'none of {len(rows)} starts verified'}: try more starts "
                                    "(solver.relaxed.starts), another seed, or a longer solver.time_limit")
    return SolverOutput(best.variables, PlanStatus.TIME_LIMIT if cut else PlanStatus.FEASIBLE, best.objective,
                        **common, message=limit)
