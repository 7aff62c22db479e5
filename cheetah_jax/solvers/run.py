"""The solver registry and :func:`run_solver`, the one entry point that runs, records and certifies a solve.

``SOLVERS`` maps a name to ``module:function``, imported lazily so that each solver's heavy dependencies (JAX,
SCIP, CasADi) load only when used. A solver function has the signature

    solve(problem: Problem, options: SolverConfig, start: Variables | None, tol: float) -> SolverOutput

(``options`` is the config's ``[solver]`` section; ``tol`` the verifier tolerance at which the solver certifies
its candidates). :func:`run_solver` wraps it: it times it, catches a crash as ``PlanStatus.ERROR``, builds the
:class:`~cheetah_jax.plan.Plan` with its :class:`~cheetah_jax.solvers.output.SolverReport`, and re-checks the
plan with the independent verifier, downgrading any claim of a plan that fails it to
``PlanStatus.FAILED_VERIFICATION``. The plan's ``solver.phases`` says where the seconds went
(:mod:`cheetah_jax.phases`), the solve's seconds that no phase accounts for as ``other``.
"""

from __future__ import annotations

import importlib
import time
from typing import Callable

import numpy as np

from cheetah_jax import phases
from cheetah_jax.config import ConfigError, PlanConfig
from cheetah_jax.plan import Plan, make_plan
from cheetah_jax.program import NUMPY, Problem, Variables, objective
from cheetah_jax.robot import resolve_plan_config
from cheetah_jax.solvers.output import SolverOutput, SolverReport, VerificationSummary
from cheetah_jax.solvers.status import PlanStatus
from cheetah_jax.verify import DEFAULT_TOL, verify

SOLVERS: dict[str, str] = {
    "relaxed": "cheetah_jax.solvers.relaxed:solve",  # penalty homotopy + our gradient methods, jitted JAX
    "ipopt": "cheetah_jax.solvers.ipopt_relaxed:solve",  # the same relaxed program and homotopy, Ipopt/CasADi
    "scip": "cheetah_jax.solvers.scip:solve",  # global MINLP branch-and-bound (PySCIPOpt)
    "bonmin": "cheetah_jax.solvers.bonmin:solve",  # NLP branch-and-bound, Ipopt at the nodes (CasADi)
    "enumerate": "cheetah_jax.solvers.enumerate:solve",  # every contact sequence, one NLP each (Ipopt or JAX)
    "fixed_schedule": "cheetah_jax.solvers.fixed_schedule:solve",  # one hand-chosen schedule (Ipopt or JAX)
}


def get_solver(name: str) -> Callable[..., SolverOutput]:
    if name not in SOLVERS:
        raise ConfigError(f"solver '{name}' is unknown: choose one of {sorted(SOLVERS)}")
    module, function = SOLVERS[name].split(":")
    return getattr(importlib.import_module(module), function)


def run_solver(cfg: PlanConfig, start: Plan | None = None, tol: float | None = None) -> Plan:
    """Solve ``cfg`` with ``cfg.solver.name``; return a certified :class:`~cheetah_jax.plan.Plan`.

    ``start`` is a plan to start from (its variables go to the solver); ``tol`` the verifier tolerance, for the
    solver's own certification and the final check (None: :data:`~cheetah_jax.verify.DEFAULT_TOL`; 0 means 0).
    """
    tol = DEFAULT_TOL if tol is None else tol
    since = phases.mark()
    with phases.phase("problem build", "the resolved config and problem"):
        cfg = resolve_plan_config(cfg)
        problem = Problem.from_config(cfg)
    with phases.phase("imports", f"the {cfg.solver.name} solver's modules"):
        solve = get_solver(cfg.solver.name)
    start_variables = None if start is None else start.variables
    started, inside = time.perf_counter(), phases.mark()
    try:
        out = solve(problem, cfg.solver, start_variables, tol)
    except Exception as exc:  # a crash is a result to report, not a reason to lose the run
        out = SolverOutput.crash(exc, start_variables is not None)
    report = SolverReport.of(cfg.solver.name, time.perf_counter() - started, out)
    phases.record("other", max(report.solve_time_s - phases.seconds(inside), 0.0),
                  f"the {cfg.solver.name} solve, not broken down")
    variables = out.variables
    if variables is not None:
        variables = Variables(*(np.asarray(part, dtype=float) for part in variables))
    value = out.objective
    if variables is not None and value is None:
        value = float(objective(problem, variables, NUMPY))
    plan = make_plan(cfg, variables, out.status.value, value, report)
    with phases.phase("verification", "the plan, by the independent verifier"):
        check = verify(plan, tol)
    report.verification = VerificationSummary.of(check)
    report.details["phases"] = phases.snapshot(since)
    if out.status.has_plan and not check.ok:
        report.claimed_status = out.status.value
        plan.status = PlanStatus.FAILED_VERIFICATION.value
    return plan
