"""Ipopt as the schedule search's fixed-contact solver (a
:class:`~cheetah_jax.relaxed.second_order.schedule_search.BatchSolver`).

Each contact schedule of a batch is solved on its stones: the foothold schedules of
:func:`~cheetah_jax.program.nearest_stones.stone_choices`, the relaxation's region bits first, then the nearest
stones, one Ipopt solve each (contact and region entries pinned, from the schedule's initial guess, every plan
checked by the verifier) until one certifies or ``search_stones`` were tried; the schedule's row is that plan's,
or the last one tried. Off foothold terrain that is one solve, as in the JAX search. Its contact *prices* are the
gradient of the Lagrangian with respect to the contacts at the solution,

    g = d/dc (J(z) + lam_g^T g(z)),

with Ipopt's constraint multipliers ``lam_g`` (>= 0 on active upper bounds, the sign of the JAX interior point's
``y`` and ``lam``) and no homotopy penalty: the first-order change of the program's cost when a contact moves,
what the search ranks its moves by. Warm starts (``search_warm_start``) are not taken: every solve starts from its
schedule's initial guess.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import casadi
import numpy as np

from cheetah_jax import phases, program
from cheetah_jax.solvers import nlp as casadi_nlp
from cheetah_jax.relaxed.second_order.schedule_search import Solved
from cheetah_jax.verify import verify_variables


def contact_price_function(nlp: casadi_nlp.CasadiNlp) -> casadi.Function:
    """``(z, lam_g) -> d/dc (f + lam_g^T g)`` at penalty 0, the contact entries only (flattened contact shape)."""
    lam_g = casadi.SX.sym("lam_g", nlp.g.shape[0])
    gradient = casadi.gradient(nlp.f + casadi.dot(lam_g, nlp.g), nlp.x)
    contact = nlp.layout.slices["contact"]
    return casadi.Function("contact_prices", [nlp.x, nlp.p, lam_g], [gradient[contact.start:contact.stop]])


def contact_prices(prices: casadi.Function, z: np.ndarray, lam_g: np.ndarray) -> np.ndarray:
    """The contact prices at ``z`` with multipliers ``lam_g`` (flattened contact shape)."""
    return np.asarray(prices(z, 0.0, lam_g), float).ravel()


@dataclasses.dataclass
class IpoptSchedules:
    """Fixed-contact Ipopt solves of one task's schedules, each call ending by ``ipopt``'s deadline."""

    problem: program.Problem
    nlp: casadi_nlp.CasadiNlp
    ipopt: casadi_nlp.DeadlineIpopt
    prices: casadi.Function
    tol: float
    stones: int = 1  # stone choices solved per schedule at most (``search_stones``)
    relaxed_region: np.ndarray | None = None  # region bits of the relaxation (contact shape + (R,)), or None
    solve_time_s: float = 0.0
    verify_time_s: float = 0.0

    @functools.cached_property
    def bounds(self) -> tuple[program.Variables, program.Variables]:
        """The task's ``variable_bounds``, once for every schedule solved."""
        return program.variable_bounds(self.problem)

    def __call__(self, batch: np.ndarray, deadline: float, starts: list | None = None,
                 early_stop: bool = True) -> list[Solved]:
        """Each schedule on its stone choices (Ipopt has no early infeasibility stop: ``early_stop`` is moot)."""
        out, verified_before = [], self.verify_time_s
        for schedule in batch:
            solved = self.solve_on_stones(schedule, deadline)
            if solved is None:
                break
            out.append(solved)
        phases.record("verification", self.verify_time_s - verified_before, f"{len(out)} schedules' plans")
        return out

    def solve_on_stones(self, schedule: np.ndarray, deadline: float) -> Solved | None:
        """The first certified plan of ``schedule`` over its stone choices, else the last one tried; None when
        the deadline cut its first solve."""
        solved = None
        stones = program.nearest_stones.stone_choices(self.problem, schedule, self.relaxed_region, bounds=self.bounds)
        for footholds in stones[:self.stones]:
            solver = self.ipopt.solver() if time.time() < deadline else None
            if solver is None:
                break
            result = casadi_nlp.solve_fixed_contacts(solver, self.nlp, self.problem, self.bounds, footholds)
            self.solve_time_s += result.solve_time_s
            if result.return_status == "Maximum_WallTime_Exceeded":
                break
            tic = time.perf_counter()
            check = verify_variables(self.problem, result.variables, self.tol)
            self.verify_time_s += time.perf_counter() - tic
            row = {"schedule": program.sequence_label(schedule), "footholds": program.footholds.label(
                       self.problem, footholds), "status": result.return_status, "iterations": result.iterations,
                   "objective": result.objective, "verified": check.ok, "max_violation": check.max_violation,
                   "failed_groups": check.failed_groups}
            z, lam_g = result.z, result.lam_g
            solved = Solved(row, result.variables, check,
                            lambda z=z, lam_g=lam_g: contact_prices(self.prices, z, lam_g))
            if check.ok:
                break
        return solved
