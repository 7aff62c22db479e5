"""The planning program as a CasADi NLP, built from the one shared definition (:mod:`cheetah_jax.program`).

With ``z = Layout(problem).flatten(v)`` the NLP is

    min_z  f(z) + p * sum_j c_j (1 - c_j)
    s.t.   lbg <= g(z) <= ubg,   lbx <= z <= ubx,

where ``g`` stacks every :data:`~cheetah_jax.program.CONSTRAINT_GROUPS` residual (equality rows with
``lbg = ubg = 0``, inequality rows with ``lbg = -inf, ubg = 0``), ``f`` is the program's objective, ``c`` are the
contact (and foothold region) entries and ``p`` is a parameter (the penalty weight of a relaxation homotopy; 0 gives
the plain program). One NLP serves three uses, which differ only in bounds and in how the contact entries are treated:

* integer contact (Bonmin): pass ``nlp.discrete`` to ``nlpsol``; contact bounds ``[0, 1]``;
* fixed contacts (enumeration): contact bounds pinned to a schedule (``with_fixed_contacts``), Ipopt;
* relaxed contacts (the Ipopt peer of the relaxed planner): contacts continuous in ``[0, 1]``, ``p > 0``.

Residual rows are built on numpy object arrays of CasADi ``SX`` scalars through the program's object backend,
so the rows are exactly those the verifier checks.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import casadi
import numpy as np

from cheetah_jax import phases, program
from cheetah_jax.program import Kind

BACKEND = program.object_backend(casadi.sin, casadi.cos)

#: Ipopt settings for certified plans: constraint violation well inside the verifier's 1e-5, quiet output.
IPOPT_DEFAULTS: dict[str, Any] = {
    "ipopt.tol": 1e-8,
    "ipopt.constr_viol_tol": 1e-8,
    "ipopt.acceptable_constr_viol_tol": 1e-7,
    "ipopt.max_iter": 3000,
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": False,
}


@dataclasses.dataclass(frozen=True)
class CasadiNlp:
    """The symbolic NLP and its numeric bounds; ``group_rows`` maps each constraint group to its rows of g."""

    layout: program.Layout
    x: casadi.SX
    p: casadi.SX
    f: casadi.SX
    g: casadi.SX
    lbg: np.ndarray
    ubg: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    discrete: list[bool]
    group_rows: dict[str, slice]

    def problem(self) -> dict[str, casadi.SX]:
        """The dict ``casadi.nlpsol`` takes."""
        return {"x": self.x, "p": self.p, "f": self.f, "g": self.g}


@dataclasses.dataclass(frozen=True)
class NlpResult:
    """One ``nlpsol`` call: the variables found, the cost (without penalty), the solver's own verdict, and the
    constraint multipliers ``lam_g`` (CasADi's sign: >= 0 where an upper bound of g is active)."""

    variables: program.Variables
    z: np.ndarray
    lam_g: np.ndarray
    objective: float
    return_status: str
    success: bool
    iterations: int
    solve_time_s: float


def symbols(n: int, name: str = "z") -> tuple[casadi.SX, np.ndarray]:
    """A CasADi vector symbol and the same entries as a numpy object array (for the object backend)."""
    x = casadi.SX.sym(name, n)
    entries = np.empty(n, dtype=object)
    for i in range(n):
        entries[i] = x[i]
    return x, entries


def stack(rows: np.ndarray) -> casadi.SX:
    return casadi.vertcat(*[casadi.SX(r) for r in np.ravel(rows)])


def build_nlp(problem: program.Problem, lower: program.Variables | None = None,
              upper: program.Variables | None = None) -> CasadiNlp:
    """The CasADi NLP of ``problem``; bounds default to :func:`~cheetah_jax.program.variable_bounds`."""
    with phases.phase("problem build", "the CasADi NLP"):
        return _build_nlp(problem, lower, upper)


def _build_nlp(problem: program.Problem, lower: program.Variables | None,
               upper: program.Variables | None) -> CasadiNlp:
    if lower is None or upper is None:
        lower, upper = program.variable_bounds(problem)
    layout = program.Layout(problem)
    x, entries = symbols(layout.size)
    v = layout.unflatten(entries)
    rows, lbg, ubg, group_rows = [], [], [], {}
    start = 0
    for group in program.CONSTRAINT_GROUPS:
        r = stack(group.residual(problem, v, BACKEND))
        n = r.shape[0]
        rows.append(r)
        lbg.append(np.zeros(n) if group.kind is Kind.EQUALITY else np.full(n, -np.inf))
        ubg.append(np.zeros(n))
        group_rows[group.name] = slice(start, start + n)
        start += n
    discrete = layout.discrete()
    penalty_weight = casadi.SX.sym("penalty")
    c = casadi.vertcat(*[x[i] for i in np.flatnonzero(discrete)])
    f = casadi.SX(program.objective(problem, v, BACKEND)) + penalty_weight * casadi.sum1(c * (1 - c))
    return CasadiNlp(
        layout=layout, x=x, p=penalty_weight, f=f, g=casadi.vertcat(*rows),
        lbg=np.concatenate(lbg), ubg=np.concatenate(ubg),
        lbx=np.asarray(layout.flatten(lower, program.NUMPY), float),
        ubx=np.asarray(layout.flatten(upper, program.NUMPY), float),
        discrete=discrete, group_rows=group_rows)


def ipopt(nlp: CasadiNlp, *, tol: float | None = None, max_iter: int | None = None,
          linear_solver: str | None = None, max_wall_time: float | None = None,
          iteration_callback: casadi.Function | None = None, exact_bounds: bool = False) -> casadi.Function:
    """An Ipopt solver of ``nlp`` (built once, reusable with other bounds, starts and penalty weights).

    :data:`IPOPT_DEFAULTS`, with each setting given here (not None) in place of its default;
    ``iteration_callback`` is called at every iteration and stops the solve by returning nonzero.
    ``exact_bounds`` keeps Ipopt from relaxing the bounds (``bound_relax_factor`` 0) and asks the constraint
    violation to ``tol``.
    """
    given = {"ipopt.tol": tol, "ipopt.constr_viol_tol": tol if exact_bounds else None,
             "ipopt.bound_relax_factor": 0.0 if exact_bounds else None, "ipopt.max_iter": max_iter,
             "ipopt.linear_solver": linear_solver, "ipopt.max_wall_time": max_wall_time,
             "iteration_callback": iteration_callback}
    options = IPOPT_DEFAULTS | {key: value for key, value in given.items() if value is not None}
    return casadi.nlpsol("ipopt_plan", "ipopt", nlp.problem(), options)


def configured_ipopt(nlp: CasadiNlp, options, max_wall_time: float | None = None,
                     iteration_callback: casadi.Function | None = None) -> casadi.Function:
    """:func:`ipopt` with the ``[solver.ipopt]`` settings ``options`` (tolerance, iterations, linear solver)."""
    return ipopt(nlp, tol=options.tol, max_iter=options.max_iter, linear_solver=options.linear_solver,
                 max_wall_time=max_wall_time, iteration_callback=iteration_callback)


class DeadlineIpopt:
    """Ipopt solvers of one NLP whose every call ends by a deadline, to within ``slack`` seconds.

    Ipopt's ``max_wall_time`` is fixed when CasADi builds the solver and counts from the start of each call, so
    :meth:`solver` hands out a solver built with ``max_wall_time`` = the time left (or ``cap``, if smaller) and
    reuses it while its ``max_wall_time`` exceeds the time left by at most ``slack``: a call started at time ``t``
    stops by ``min(t + cap, deadline + slack)``. Time runs one way, so a solver is rebuilt (about 0.15 s on a
    4 x 10 grid) at most once per ``slack`` seconds. :meth:`solver` returns None once the deadline has passed.
    """

    def __init__(self, build, deadline: float, slack: float, cap: float | None = None):
        """``build(max_wall_time)`` makes a solver; ``deadline`` is a ``time.time()`` value."""
        self._build, self.deadline, self.slack, self.cap = build, deadline, slack, cap
        self._solver, self._wall = None, 0.0

    def capped(self) -> bool:
        """Whether a call started now is cut by the deadline (rather than by ``cap``)."""
        return self.cap is None or self.deadline - time.time() < self.cap

    def solver(self) -> casadi.Function | None:
        left = self.deadline - time.time()
        if left <= 0:
            return None
        wall = left if self.cap is None else min(left, self.cap)
        if self._solver is None or self._wall > wall + self.slack:
            self._solver, self._wall = self._build(wall), wall
        return self._solver


def deadline_slack(time_limit: float) -> float:
    """How far past ``solver.time_limit`` one Ipopt call may run: 2 % of it plus 1 s (well inside the 10 % + 5 s
    every solver keeps)."""
    return 0.02 * time_limit + 1.0


def solve(solver: casadi.Function, nlp: CasadiNlp, start: program.Variables, *, lbx: np.ndarray | None = None,
          ubx: np.ndarray | None = None, penalty: float = 0.0) -> NlpResult:
    """Run ``solver`` from ``start``; ``lbx``/``ubx`` override the NLP's bounds (e.g. pinned contacts)."""
    x0 = np.asarray(nlp.layout.flatten(start, program.NUMPY), float)
    lbx = nlp.lbx if lbx is None else lbx
    ubx = nlp.ubx if ubx is None else ubx
    tic = time.perf_counter()
    out = solver(x0=np.clip(x0, lbx, ubx), lbx=lbx, ubx=ubx, lbg=nlp.lbg, ubg=nlp.ubg, p=penalty)
    elapsed = time.perf_counter() - tic
    phases.record("iterations", elapsed, "Ipopt")
    stats = solver.stats()
    z = np.asarray(out["x"], float).ravel()
    c = z[np.asarray(nlp.discrete)]
    return NlpResult(
        variables=nlp.layout.unflatten(z), z=z, lam_g=np.asarray(out["lam_g"], float).ravel(),
        objective=float(out["f"]) - penalty * float(np.sum(c * (1 - c))),
        return_status=str(stats.get("return_status", "unknown")), success=bool(stats.get("success", False)),
        iterations=int(stats.get("iter_count", -1)), solve_time_s=elapsed)


def solve_fixed_contacts(solver: casadi.Function, nlp: CasadiNlp, problem: program.Problem,
                         bounds: tuple[program.Variables, program.Variables], schedule) -> NlpResult:
    """Solve with the contact entries pinned to the 0/1 ``schedule``, from ``initial_guess(problem, schedule)``."""
    lower, upper = program.with_fixed_contacts(*bounds, schedule)
    return solve(solver, nlp, program.initial_guess(problem, schedule),
                 lbx=nlp.layout.flatten(lower, program.NUMPY), ubx=nlp.layout.flatten(upper, program.NUMPY))
