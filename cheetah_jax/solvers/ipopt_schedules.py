"""Ipopt as the schedule search's fixed-contact solver (a
:class:`~cheetah_jax.relaxed.second_order.schedule_search.BatchSolver`).

Each contact schedule of a batch is solved on its stones: the foothold schedules of
:func:`~cheetah_jax.program.nearest_stones.stone_choices`, the relaxation's region bits first, then the nearest
stones, one Ipopt solve each (contact and region entries pinned, from the schedule's initial guess, every plan
checked by the verifier) until one certifies or ``search_stones`` were tried; the schedule's row is that plan's,
or the last one tried. Off foothold terrain that is one solve, as in the JAX search. Each solve stops early as
locally infeasible by the JAX interior point's test with Ipopt's own window and decrease (:class:`StallStop`,
``[solver.ipopt] stall_window`` and ``stall_decrease``), unless the search asks for a solve without it (its
``re-solve`` move): before, every infeasible stone choice ran to ``search_iterations`` (500 on the foothold tasks,
4-25 s each at load 6-8), and the peer solved 9 of the stairs' schedules in 360 s where the JAX search, whose
infeasible solves stop near 19 iterations, solved 77. Its contact *prices* are the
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
from cheetah_jax.optim.second_order.interior_point import IpOptions
from cheetah_jax.solvers import nlp as casadi_nlp
from cheetah_jax.relaxed.second_order.schedule_search import STOPPED_EARLY, Solved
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


class StallStop(casadi.Callback):
    """Ipopt's iteration callback ending a solve as locally infeasible by the JAX interior point's test
    (:mod:`cheetah_jax.optim.second_order.interior_point`, "Local infeasibility, detected early"): at every
    ``window``-th iteration it stops the solve when the least constraint violation so far (the infinity norm of
    ``g`` outside ``[lbg, ubg]``) is above the interior point's ``stall_violation`` and above ``decrease`` times
    its value one window earlier (the first window only records). :meth:`arm` starts a solve's count with a
    window, 0 = off; ``stopped`` says whether the last solve was stopped by it."""

    def __init__(self, nlp: casadi_nlp.CasadiNlp, decrease: float):
        casadi.Callback.__init__(self)
        self.violation, self.decrease = float(IpOptions().stall_violation), decrease
        self.lbg, self.ubg = nlp.lbg, nlp.ubg
        self.sizes = {"x": nlp.x.shape[0], "f": 1, "g": nlp.g.shape[0], "lam_x": nlp.x.shape[0],
                      "lam_g": nlp.g.shape[0], "lam_p": nlp.p.shape[0]}
        self.arm(0)
        self.construct("stall_stop", {})

    def arm(self, window: int) -> None:
        self.window, self.iteration, self.least, self.at_window, self.stopped = window, 0, np.inf, np.inf, False

    def get_n_in(self):
        return casadi.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return casadi.nlpsol_out(i)

    def get_name_out(self, i):
        return "stop"

    def get_sparsity_in(self, i):
        return casadi.Sparsity.dense(self.sizes[casadi.nlpsol_out(i)])

    def eval(self, arg):
        g = np.asarray(arg[2], float).ravel()
        self.least = min(self.least, float(np.max(np.maximum(np.maximum(self.lbg - g, g - self.ubg), 0.0),
                                                  initial=0.0)))
        self.iteration += 1
        if self.window > 0 and self.iteration % self.window == 0:
            self.stopped = self.least > self.violation and self.least > self.decrease * self.at_window
            self.at_window = self.least
        return [1 if self.stopped else 0]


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
    stall: StallStop | None = None  # the iteration callback of ``ipopt``'s solvers, or None (no early stop)
    stall_window: int = 0  # its window when the search asks for the early stop (``[solver.ipopt] stall_window``)
    solved: set[bytes] | None = None  # foothold schedules solved so far, skipped when they come again; None: all
    solve_time_s: float = 0.0
    verify_time_s: float = 0.0

    @functools.cached_property
    def bounds(self) -> tuple[program.Variables, program.Variables]:
        """The task's ``variable_bounds``, once for every schedule solved."""
        return program.variable_bounds(self.problem)

    def __call__(self, batch: np.ndarray, deadline: float, starts: list | None = None,
                 early_stop: bool = True) -> list[Solved]:
        """Each schedule on its stone choices, each solve with the early infeasibility stop if ``early_stop``."""
        out, verified_before = [], self.verify_time_s
        for schedule in batch:
            solved = self.solve_on_stones(schedule, deadline, self.stall_window if early_stop else 0)
            if solved is None:
                break
            out.append(solved)
        phases.record("verification", self.verify_time_s - verified_before, f"{len(out)} schedules' plans")
        return out

    def solve_on_stones(self, schedule: np.ndarray, deadline: float, stall_window: int = 0) -> Solved | None:
        """The first certified plan of ``schedule`` over its stone choices (those not ``solved`` before), else the
        last one tried; None when the deadline cut its first solve or every choice was solved before.
        ``stall_window`` > 0 stops a solve early (:class:`StallStop`)."""
        solved = None
        stones = program.nearest_stones.stone_choices(self.problem, schedule, self.relaxed_region, bounds=self.bounds)
        if self.solved is not None:
            stones = [footholds for footholds in stones if footholds.tobytes() not in self.solved]
        for footholds in stones[:self.stones]:
            solver = self.ipopt.solver() if time.time() < deadline else None
            if solver is None:
                break
            if self.solved is not None:
                self.solved.add(footholds.tobytes())
            if self.stall is not None:
                self.stall.arm(stall_window)
            result = casadi_nlp.solve_fixed_contacts(solver, self.nlp, self.problem, self.bounds, footholds)
            stopped = self.stall is not None and self.stall.stopped
            self.solve_time_s += result.solve_time_s
            if result.return_status == "Maximum_WallTime_Exceeded":
                break
            tic = time.perf_counter()
            check = verify_variables(self.problem, result.variables, self.tol)
            self.verify_time_s += time.perf_counter() - tic
            row = {"schedule": program.sequence_label(schedule), "footholds": program.footholds.label(
                       self.problem, footholds), "status": STOPPED_EARLY if stopped else result.return_status,
                   "iterations": result.iterations,
                   "objective": result.objective, "verified": check.ok, "max_violation": check.max_violation,
                   "failed_groups": check.failed_groups}
            z, lam_g = result.z, result.lam_g
            solved = Solved(row, result.variables, check,
                            lambda z=z, lam_g=lam_g: contact_prices(self.prices, z, lam_g))
            if check.ok:
                break
        return solved
