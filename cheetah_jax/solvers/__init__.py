"""Solver registry and the one entry point that runs, records and certifies a solve.

``SOLVERS`` maps a name to ``module:function``, imported lazily so that each solver's heavy dependencies (JAX,
SCIP, CasADi) load only when used. A solver function has the signature
``solve(problem, cfg, start=None) -> SolverOutput``; :func:`run_solver` wraps it: it times it, catches a crash
as ``Status.ERROR``, builds the :class:`~cheetah_jax.plan.Plan`, and re-checks the plan with the independent
verifier, downgrading any claim of a plan that fails it to ``Status.FAILED_VERIFICATION``.
"""

from __future__ import annotations

import dataclasses
import importlib
import time
import traceback
from typing import Any, Callable

from cheetah_jax.status import Status

SOLVERS: dict[str, str] = {
    "relaxed": "cheetah_jax.solvers.relaxed:solve",  # penalty homotopy + our gradient methods, jitted JAX
    "ipopt": "cheetah_jax.solvers.ipopt_relaxed:solve",  # the same relaxed program and homotopy, Ipopt/CasADi
    "scip": "cheetah_jax.solvers.scip:solve",  # global MINLP branch-and-bound (PySCIPOpt)
    "bonmin": "cheetah_jax.solvers.bonmin:solve",  # NLP branch-and-bound, Ipopt at the nodes (CasADi)
    "enumerate": "cheetah_jax.solvers.enumerate:solve",  # every contact sequence, one Ipopt NLP each
    "fixed_schedule": "cheetah_jax.solvers.fixed_schedule:solve",  # one hand-chosen contact schedule, Ipopt
}


@dataclasses.dataclass
class SolverOutput:
    variables: Any  # cheetah_jax.program.Variables | None
    status: Status
    objective: float | None
    info: dict[str, Any] = dataclasses.field(default_factory=dict)


def get_solver(name: str) -> Callable:
    from cheetah_jax.config import ConfigError

    if name not in SOLVERS:
        raise ConfigError(f"solver '{name}' is unknown: choose one of {sorted(SOLVERS)}")
    module, function = SOLVERS[name].split(":")
    try:
        return getattr(importlib.import_module(module), function)
    except ModuleNotFoundError as exc:
        if exc.name == module:
            raise ConfigError(f"solver '{name}' is not built yet ({module} is missing)") from None
        raise


def run_solver(cfg, start=None, tol: float | None = None):
    """Solve ``cfg`` with ``cfg.solver.name``; return a certified :class:`~cheetah_jax.plan.Plan`."""
    import numpy as np

    from cheetah_jax.config import resolve_plan_config
    from cheetah_jax.plan import make_plan
    from cheetah_jax.program import NUMPY, Problem, Variables, objective
    from cheetah_jax.verify import DEFAULT_TOL, verify

    cfg = resolve_plan_config(cfg)
    problem = Problem.from_config(cfg)
    solve = get_solver(cfg.solver.name)
    started = time.perf_counter()
    try:
        out = solve(problem, cfg, start)
    except Exception as exc:  # a crash is a result to report, not a reason to lose the run
        out = SolverOutput(None, Status.ERROR, None,
                           {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()})
    elapsed = time.perf_counter() - started
    info = {"name": cfg.solver.name, "solve_time_s": elapsed, "gap": None, "dual_bound": None, **out.info}
    variables = out.variables
    if variables is not None:
        variables = Variables(*(np.asarray(part, dtype=float) for part in variables))
    value = out.objective
    if variables is not None and value is None:
        value = float(objective(problem, variables, NUMPY))
    plan = make_plan(cfg, variables, out.status.value, value, info)
    check = verify(plan, tol or DEFAULT_TOL)
    info["verification"] = {"ok": check.ok, "tol": check.tol, "max_violation": check.max_violation,
                            "failed_groups": check.failed_groups}
    if out.status.has_plan and not check.ok:
        info["claimed_status"] = out.status.value
        plan.status = Status.FAILED_VERIFICATION.value
    return plan
