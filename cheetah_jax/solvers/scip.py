"""SCIP: global spatial branch-and-bound on the whole mixed-integer program, with a proven dual bound.

The program of :mod:`cheetah_jax.program` is handed to SCIP as the MINLP

    min_z  t   s.t.   f(z) <= t,
                      r_e(z) = 0   for every equality group,   r_i(z) <= 0   for every inequality group,
                      l <= z <= u,  contact (and foothold region) bits in {0, 1},

where every residual is evaluated once on PySCIPOpt expressions (the object backend, with SCIP's own
``sin``/``cos``), so SCIP sees the exact rows the verifier checks. SCIP wants a linear objective, hence the
epigraph variable ``t``. SCIP bounds the nonconvex rows (bilinear rotation dynamics ``h (p - r) x F``,
trigonometric kinematics ``R(theta)(p - r)``) by convex relaxations refined by spatial branching, so its dual
bound is a valid lower bound on the cost of every plan and ``gap = |primal - dual| / min(|primal|, |dual|)``
(SCIP's definition) is a proof of quality, up to SCIP's feasibility tolerance (``solver.scip.feasibility_tol``).
The bounds and extra rows SCIP gets are those of :mod:`cheetah_jax.solvers.tightening` (each switchable).
SCIP's branch-and-bound runs on one thread.

A start plan (from any solver) is offered as a complete solution; when SCIP rejects it as infeasible at its
tolerances, its contact bits are offered again as a partial solution, which SCIP's completion heuristic
extends by solving the remaining continuous problem. The output's ``start`` says which of the two happened.
"""

from __future__ import annotations

import math
import time
import traceback
from typing import Any

import numpy as np
import pyscipopt

from cheetah_jax import program
from cheetah_jax.program import Kind
from cheetah_jax.solvers import scip_rounding, tightening
from cheetah_jax.solvers.diagnose import infeasibility_message
from cheetah_jax.solvers.output import BoundSample, SolverOutput, StartUse, ignored_start
from cheetah_jax.solvers.status import PlanStatus

GUARANTEE = "global (spatial branch-and-bound: the dual bound is proven, the gap is a certificate)"

_LIMIT_STATUSES = frozenset({
    "timelimit", "nodelimit", "totalnodelimit", "stallnodelimit", "memlimit", "sollimit", "bestsollimit",
    "restartlimit", "userinterrupt",
})
_INFINITY = 1e20
BACKEND = program.object_backend(pyscipopt.sin, pyscipopt.cos, "scip")


def map_status(scip_status: str, has_solution: bool) -> PlanStatus:
    """Our status for SCIP's: proven (within the gap limit), limit hit (with or without incumbent), infeasible."""
    if scip_status in ("optimal", "gaplimit"):
        return PlanStatus.OPTIMAL
    if scip_status == "infeasible":
        return PlanStatus.INFEASIBLE
    if scip_status in _LIMIT_STATUSES:
        return PlanStatus.TIME_LIMIT if has_solution else PlanStatus.NO_SOLUTION
    return PlanStatus.ERROR  # unbounded, inforunbd, unknown: impossible for a bounded program, so a bug or numerics


def finite_or_none(value: float) -> float | None:
    """SCIP reports infinity as +-1e20; JSON gets None instead."""
    return None if not math.isfinite(value) or abs(value) >= _INFINITY else float(value)


def relative_gap(primal: float | None, dual: float | None) -> float | None:
    """SCIP's gap ``|primal - dual| / min(|primal|, |dual|)``; None where it is infinite or undefined."""
    if primal is None or dual is None:
        return None
    if primal == dual:
        return 0.0
    if primal * dual <= 0:
        return None
    return abs(primal - dual) / min(abs(primal), abs(dual))


class IncumbentHistory(pyscipopt.Eventhdlr):
    """Records (time, primal bound, dual bound) at every new incumbent and every ``interval`` s of solving.

    Samples are taken when an LP is solved, the dual bound improves (also inside the long root node) or a node
    is finished. ``dual`` is the larger of SCIP's dual bound (``scip_dual``) and ``dual_floor``, a valid bound
    SCIP does not know; when the floor brings the gap within ``gap_limit``, the search is stopped
    (``stopped_at_gap``).
    """

    _EVENTS = (pyscipopt.SCIP_EVENTTYPE.BESTSOLFOUND, pyscipopt.SCIP_EVENTTYPE.NODESOLVED,
               pyscipopt.SCIP_EVENTTYPE.LPSOLVED, pyscipopt.SCIP_EVENTTYPE.DUALBOUNDIMPROVED)

    def __init__(self, interval: float, dual_floor: float = -math.inf, gap_limit: float = 0.0):
        self.interval = interval
        self.dual_floor = dual_floor
        self.gap_limit = gap_limit
        self.stopped_at_gap = False
        self.rows: list[BoundSample] = []
        self._last_sample = -math.inf

    def eventinit(self):
        for event in self._EVENTS:
            self.model.catchEvent(event, self)

    def eventexit(self):
        for event in self._EVENTS:
            self.model.dropEvent(event, self)

    def eventexec(self, event):
        model = self.model
        now = model.getSolvingTime()
        if event.getType() == pyscipopt.SCIP_EVENTTYPE.BESTSOLFOUND:
            # the primal bound is updated after this event; the new best solution already holds the value
            self.record(now, model.getSolObjVal(model.getBestSol()), model.getDualbound(), "incumbent")
        elif now - self._last_sample >= self.interval:
            self.record(now, model.getPrimalbound(), model.getDualbound(), "sample")

    def record(self, now: float, primal: float, dual: float, event: str) -> None:
        primal, scip_dual = finite_or_none(primal), finite_or_none(dual)
        dual = self.dual(dual)
        self.rows.append(BoundSample(round(now, 4), primal, dual, scip_dual, event))
        self._last_sample = now
        gap = relative_gap(primal, dual)
        if event in ("incumbent", "sample") and gap is not None and gap <= self.gap_limit and dual != scip_dual:
            self.stopped_at_gap = True
            self.model.interruptSolve()

    def dual(self, scip_dual: float) -> float | None:
        """The better of SCIP's dual bound and the floor."""
        return finite_or_none(max(scip_dual, self.dual_floor))


class ScipProgram:
    """The SCIP model of a problem: one SCIP variable per layout entry, every residual row, the epigraph."""

    def __init__(self, problem: program.Problem, options):
        self.problem = problem
        self.layout = program.Layout(problem)
        self.model = pyscipopt.Model("cheetah")
        lower, upper = tightening.solver_bounds(problem, options)
        lo = self.lower = self.layout.flatten(lower, program.NUMPY)
        hi = self.upper = self.layout.flatten(upper, program.NUMPY)
        names = self.layout.names()
        self.binary = np.asarray(self.layout.discrete())
        self.z = np.empty(self.layout.size, dtype=object)
        for i in range(self.layout.size):
            self.z[i] = self.model.addVar(names[i], vtype="B" if self.binary[i] else "C", lb=lo[i], ub=hi[i])
        self.variables = self.layout.unflatten(self.z)
        self.violated_constant_rows: list[str] = []
        for group in program.CONSTRAINT_GROUPS:
            self.add_rows(group.name, group.kind, group.residual(problem, self.variables, BACKEND))
        for name, rows in tightening.extra_rows(problem, self.variables, lower, upper, options, BACKEND).items():
            self.add_rows(name, Kind.INEQUALITY, rows)
        self.objective_bound = tightening.objective_lower_bound(problem, options)
        impose = options.objective_bound == "impose"
        self.epigraph = self.model.addVar("objective", lb=self.objective_bound if impose else 0.0, ub=None)
        self.model.addCons(program.objective(problem, self.variables, BACKEND) <= self.epigraph, name="epigraph")
        self.model.setObjective(self.epigraph, "minimize")

    def add_rows(self, name: str, kind: Kind, rows: np.ndarray) -> None:
        for index, row in enumerate(np.ravel(rows)):
            if not isinstance(row, (pyscipopt.scip.Expr, pyscipopt.scip.GenExpr)):
                # a row without variables (fixed by the problem's numbers) is checked here, not by SCIP
                value = float(row)
                if (abs(value) if kind is Kind.EQUALITY else value) > 1e-9:
                    self.violated_constant_rows.append(f"{name}[{index}]")
                continue
            self.model.addCons(row == 0 if kind is Kind.EQUALITY else row <= 0, name=f"{name}[{index}]")

    def values(self, sol) -> program.Variables:
        z = np.array([self.model.getSolVal(sol, var) for var in self.z])
        z[self.binary] = np.round(z[self.binary])  # binaries, integral within SCIP's tolerance
        return self.layout.unflatten(z)

    def try_solution(self, plan: program.Variables, heuristic: pyscipopt.Heur | None = None) -> float | None:
        """Offer ``plan`` to SCIP as a solution of the original problem (before the solve, or from ``heuristic``
        during it); SCIP stores it if it satisfies every row at SCIP's tolerances. Its cost if stored, else None."""
        # inside the bounds already if feasible, except entries a dominance fixes (their value is immaterial)
        z = np.clip(np.asarray(self.layout.flatten(plan, program.NUMPY), float), self.lower, self.upper)
        cost = float(program.objective(self.problem, self.layout.unflatten(z), program.NUMPY))
        model = self.model
        sol = model.createOrigSol(heuristic) if heuristic is not None else model.createSol()
        for var, value in zip(self.z, z):
            model.setSolVal(sol, var, float(value))
        model.setSolVal(sol, self.epigraph, cost)
        if heuristic is not None:
            return cost if model.trySol(sol, printreason=False, completely=True) else None
        if model.checkSol(sol, printreason=False, completely=True, original=True):
            model.addSol(sol)
            return cost
        model.freeSol(sol)
        return None

    def offer_start(self, start: program.Variables, partial: bool) -> StartUse:
        """Hand ``start`` to SCIP as a complete solution, else (if ``partial``) its contact bits alone."""
        try:
            v = program.Variables(*(np.asarray(part, dtype=float) for part in start))
            z = np.asarray(self.layout.flatten(v, program.NUMPY), float)
        except (AttributeError, TypeError, ValueError) as exc:
            return StartUse(True, accepted=False, reason=f"start plan does not fit this problem: {exc}")
        if z.shape != (self.layout.size,):
            return StartUse(True, accepted=False,
                            reason=f"start plan has {z.size} values, this problem {self.layout.size}")
        cost = self.try_solution(v)
        if cost is not None:
            return StartUse(True, accepted=True, mode="complete solution", objective=cost)
        if not partial:
            return StartUse(True, accepted=False, reason="infeasible at SCIP's tolerances")
        z = np.clip(z, self.lower, self.upper)
        model = self.model
        sol = model.createPartialSol()
        for var, value in zip(self.z[self.binary], z[self.binary]):
            model.setSolVal(sol, var, float(round(value)))
        model.addSol(sol)
        return StartUse(True, accepted=False, mode="partial (contact bits only)",
                        reason="the complete start is infeasible at SCIP's tolerances; its rounded contact bits were "
                               "passed to SCIP's completion heuristic")


def configure(model: pyscipopt.Model, solver_cfg, options, time_limit: float) -> None:
    """SCIP's parameters; ``time_limit`` is what is left of ``solver.time_limit`` once the model is built."""
    model.setParam("limits/time", max(time_limit, 1e-3))
    model.setParam("limits/gap", solver_cfg.gap_limit)
    model.setParam("limits/nodes", solver_cfg.node_limit)
    model.setParam("randomization/randomseedshift", solver_cfg.seed)
    model.setParam("numerics/feastol", options.feasibility_tol)
    if options.emphasis == "feasibility":
        model.setEmphasis(pyscipopt.SCIP_PARAMEMPHASIS.FEASIBILITY)
    elif options.emphasis == "aggressive_heuristics":
        model.setHeuristics(pyscipopt.SCIP_PARAMSETTING.AGGRESSIVE)
    if not options.obbt:
        model.setParam("propagating/obbt/freq", -1)
    model.setParam("separating/maxroundsroot", options.root_cut_rounds)
    if not options.verbose:
        model.hideOutput()


def solve(problem: program.Problem, options, start: program.Variables | None, tol: float) -> SolverOutput:
    """One branch-and-bound search; SCIP's incumbent is certified by run_solver's final check at ``tol``."""
    scip_options = options.scip
    tic = time.perf_counter()
    scip = ScipProgram(problem, scip_options)
    model = scip.model
    details: dict[str, Any] = {"build_time_s": time.perf_counter() - tic, "n_variables": model.getNVars(),
                               "n_constraints": model.getNConss(), "tightening": tightening.describe(scip_options)}
    if scip.violated_constant_rows:
        violated = ", ".join(scip.violated_constant_rows[:3])
        return SolverOutput(None, PlanStatus.INFEASIBLE, None, guarantee=GUARANTEE, details=details,
                            start=ignored_start(start is not None, "the task is infeasible before any search"),
                            message=f"rows without variables are violated ({violated}); "
                                    + infeasibility_message(problem))
    deadline = time.time() + options.time_limit - (time.perf_counter() - tic)
    rounding = scip_rounding.include(model, scip, options, deadline, tol) if scip_options.nlp_rounding else None
    configure(model, options, scip_options, deadline - time.time())  # what the heuristic's NLP build left
    start_use = scip.offer_start(start, scip_options.partial_start) if start is not None else StartUse(False)
    history = IncumbentHistory(scip_options.history_interval, scip.objective_bound, options.gap_limit)
    if start_use.accepted:
        history.record(0.0, start_use.objective, -math.inf, "start")
    model.includeEventhdlr(history, "incumbent_history", "records primal and dual bounds over time")
    error = error_traceback = None
    try:
        model.optimize()
        scip_status = model.getStatus()
    except Exception as exc:  # keep any incumbent SCIP already holds
        scip_status = "error"
        error, error_traceback = f"{type(exc).__name__}: {exc}", traceback.format_exc()
    has_solution = model.getNSols() > 0
    history.record(model.getSolvingTime(), model.getPrimalbound(), model.getDualbound(), "final")
    if scip_status == "error":
        status = PlanStatus.ERROR
    elif history.stopped_at_gap:
        status = PlanStatus.OPTIMAL  # proven within the gap limit by the objective bound
    else:
        status = map_status(scip_status, has_solution)
    primal, dual = finite_or_none(model.getPrimalbound()), history.dual(model.getDualbound())
    details |= {"scip_status": scip_status, "scip_time_s": model.getSolvingTime(), "nodes": model.getNNodes(),
                "primal_bound": primal, "scip_dual_bound": finite_or_none(model.getDualbound()),
                "objective_bound": scip.objective_bound, "n_solutions": model.getNSols(),
                "nlp_rounding": rounding.summary() if rounding is not None else None}
    variables = scip.values(model.getBestSol()) if has_solution else None
    objective = float(program.objective(problem, variables, program.NUMPY)) if has_solution else None
    return SolverOutput(
        variables, status, objective, start=start_use, guarantee=GUARANTEE, dual_bound=dual,
        gap=relative_gap(primal, dual) if has_solution else None, history=tuple(history.rows),
        message=infeasibility_message(problem) if status is PlanStatus.INFEASIBLE
        else f"time limit of {options.time_limit:g} s hit" if scip_status == "timelimit" else None,
        error=error, traceback=error_traceback, details=details)
