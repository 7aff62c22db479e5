"""An NLP rounding heuristic for SCIP: the node LP's contact bits, rounded, solved as a fixed-schedule NLP.

SCIP's own primal heuristics work on the LP and on sub-MINLPs; on the foothold tasks none of them found a plan in
minutes (measured: the feasibility pump, MPEC and sub-NLP heuristics each ran and failed), while every schedule's
continuous problem is a small NLP Ipopt solves in a fraction of a second. After each node's LP this heuristic

1. rounds the LP's contact bits at 1/2,
2. solves that schedule on up to ``solver.scip.rounding_stones`` stone choices it has not solved before, the LP's
   region bits ranking the stones (:class:`~cheetah_jax.solvers.ipopt_schedules.IpoptSchedules`: Ipopt with
   contacts and regions pinned, stopped early when its constraint violation stalls, every plan checked by the
   verifier), so a node whose LP points at other stones of a schedule gets them solved, and
3. hands a certified plan to SCIP as a solution of the original problem, which SCIP checks against its own rows
   before it becomes the incumbent. SCIP's tolerance (1e-7 on its rows, some of them the verifier's rows times
   10-20) is tighter than Ipopt's, so a plan SCIP rejects is re-solved once from itself with its bounds exact and
   Ipopt's tolerance ``POLISH_TOL`` (measured: the stairs' best plan, rejected by 1e-7 to 1e-6 on the tight big-M
   and hull rows, then accepted).

It needs the node LPs to point at schedules worth solving: with the program's big-M foothold rows alone they
lean on all-stance schedules or on stones beyond a gap; with ``foothold_hull``
(:mod:`cheetah_jax.solvers.tightening`) they reach the gap's schedules. A heuristic cannot cut a plan off, so
SCIP's dual bound and its proof stay what they were.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pyscipopt

from cheetah_jax import program
from cheetah_jax.program import footholds
from cheetah_jax.solvers import ipopt_schedules, nlp as casadi_nlp
from cheetah_jax.verify import verify_variables

POLISH_TOL = 1e-10  # Ipopt's tolerance when a certified plan SCIP rejects at its tolerances is solved again


class NlpRounding(pyscipopt.Heur):
    """The heuristic of the module docstring on one :class:`~cheetah_jax.solvers.scip.ScipProgram`."""

    def __init__(self, scip_program, ipopt_options, stones: int, deadline: float, tol: float):
        super().__init__()
        self.scip_program = scip_program
        problem = scip_program.problem
        nlp = casadi_nlp.build_nlp(problem)
        stall = ipopt_schedules.StallStop(nlp, ipopt_options.stall_decrease)
        ipopt = casadi_nlp.DeadlineIpopt(lambda wall: casadi_nlp.configured_ipopt(
            nlp, ipopt_options, max_wall_time=wall, iteration_callback=stall), deadline, 1.0)
        self.solves = ipopt_schedules.IpoptSchedules(problem, nlp, ipopt, prices=None, tol=tol, stones=stones,
                                                     stall=stall, stall_window=ipopt_options.stall_window,
                                                     solved=set())
        self.deadline, self.tol, self.max_iter = deadline, tol, ipopt_options.max_iter
        self.tried: list[dict] = []  # per call, the last stone choice it solved: footholds, status, cost, verified
        self.found: list[str] = []  # footholds of the plans SCIP stored

    def heurexec(self, heurtiming, nodeinfeasible):
        sp, model = self.scip_program, self.model
        lp = sp.layout.unflatten(np.array([model.getSolVal(None, var) for var in sp.z]))
        schedule = (np.asarray(lp.contact) > 0.5).astype(float)
        if time.time() >= self.deadline:
            return {"result": pyscipopt.SCIP_RESULT.DIDNOTRUN}
        self.solves.relaxed_region = np.asarray(lp.region, float) if sp.problem.n_regions else None
        solved = self.solves.solve_on_stones(schedule, self.deadline, self.solves.stall_window)
        if solved is None:
            return {"result": pyscipopt.SCIP_RESULT.DIDNOTRUN}
        row = solved.row
        self.tried.append({key: row[key] for key in ("footholds", "status", "objective", "verified")})
        if not solved.check.ok:
            return {"result": pyscipopt.SCIP_RESULT.DIDNOTFIND}
        if sp.try_solution(solved.plan, heuristic=self) is None:
            plan = self.polished(solved.plan)
            if plan is None or sp.try_solution(plan, heuristic=self) is None:
                return {"result": pyscipopt.SCIP_RESULT.DIDNOTFIND}
        self.found.append(row["footholds"])
        return {"result": pyscipopt.SCIP_RESULT.FOUNDSOL}

    def polished(self, plan: program.Variables) -> program.Variables | None:
        """``plan`` solved again from itself with its contacts and regions pinned at Ipopt's tolerance
        ``POLISH_TOL``; None if the deadline has passed or the verifier rejects the result."""
        time_left = self.deadline - time.time()
        if time_left <= 0:
            return None
        nlp, problem = self.solves.nlp, self.scip_program.problem
        solver = casadi_nlp.ipopt(nlp, tol=POLISH_TOL, max_iter=self.max_iter, max_wall_time=time_left,
                                  exact_bounds=True)
        lower, upper = program.with_fixed_contacts(*self.solves.bounds, footholds.join(plan.contact, plan.region))
        result = casadi_nlp.solve(solver, nlp, plan, lbx=nlp.layout.flatten(lower, program.NUMPY),
                                  ubx=nlp.layout.flatten(upper, program.NUMPY))
        return result.variables if verify_variables(problem, result.variables, self.tol).ok else None

    def summary(self) -> dict:
        return {"stone_choices_solved": len(self.solves.solved), "plans_stored": len(self.found),
                "stored": self.found, "nlp_solve_time_s": self.solves.solve_time_s, "calls": self.tried}


def include(model: pyscipopt.Model, scip_program, options, deadline: float, tol: float) -> NlpRounding:
    """Add the heuristic to ``model``, run after every node's LP; ``options`` is the whole ``[solver]`` config."""
    ipopt_options = dataclasses.replace(options.ipopt, max_iter=options.scip.rounding_iterations)
    heuristic = NlpRounding(scip_program, ipopt_options, options.scip.rounding_stones, deadline, tol)
    model.includeHeur(heuristic, "nlprounding", "rounds the node LP's contact bits and solves the schedule's NLP",
                      "Y", priority=-1000, freq=1, freqofs=0, maxdepth=-1,
                      timingmask=pyscipopt.SCIP_HEURTIMING.AFTERLPNODE)
    return heuristic
