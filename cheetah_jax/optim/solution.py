"""What every optimiser in :mod:`cheetah_jax.optim` returns.

A solve is a pure function ``x0 -> Solution``; it runs under ``jit`` and ``vmap``, so the
status is an ``int32`` array holding a :class:`OptimStatus` code rather than a Python enum.
Turn it back into words on the host with ``OptimStatus(int(solution.status)).message``.
"""

from __future__ import annotations

import enum
from typing import Any, NamedTuple

import jax.numpy as jnp


class OptimStatus(enum.IntEnum):
    CONVERGED = 0
    MAX_ITERATIONS = 1
    LINE_SEARCH_FAILED = 2
    NONFINITE = 3
    CONSTRAINTS_VIOLATED = 4
    INFEASIBLE = 5
    REGULARISATION_FAILED = 6
    LOCALLY_INFEASIBLE = 7

    @property
    def message(self) -> str:
        return _MESSAGES[self]


_MESSAGES = {
    OptimStatus.CONVERGED: "converged: the stopping tolerances were met",
    OptimStatus.MAX_ITERATIONS: (
        "iteration limit reached before the tolerances were met; raise the iteration limit, "
        "loosen the tolerance, or start from a better initial guess"
    ),
    OptimStatus.LINE_SEARCH_FAILED: (
        "the line search found no decrease along the search direction; the function is "
        "probably not smooth at this point or the tolerance is below its numerical noise "
        "(loosen the gradient tolerance or rescale the variables)"
    ),
    OptimStatus.NONFINITE: (
        "a function value or gradient became NaN or infinite; check the model for divisions "
        "by variables that can reach zero and tighten the bounds"
    ),
    OptimStatus.CONSTRAINTS_VIOLATED: (
        "the inner solves converged but the constraint violation stayed above its tolerance; "
        "the constraints may be locally infeasible: try more outer iterations, a larger "
        "penalty growth, or other initial guesses"
    ),
    OptimStatus.INFEASIBLE: (
        "locally infeasible: the line search could not reduce the constraint violation any further (the "
        "interior point has no feasibility restoration phase); for a fixed contact schedule the schedule most "
        "likely cannot meet the task; otherwise try another initial guess, or check that the bounds and "
        "constraints admit a point"
    ),
    OptimStatus.LOCALLY_INFEASIBLE: (
        "locally infeasible: the constraint violation stopped falling far from zero (its least value so far "
        "fell by less than stall_decrease over the last stall_window iterations while above stall_violation); "
        "for a fixed contact schedule the schedule most likely cannot meet the task: try another schedule; if "
        "this one should be "
        "feasible, start from another initial guess or turn the test off (stall_window = 0; for the schedule "
        "search solver.relaxed.search_stall_window = 0)"
    ),
    OptimStatus.REGULARISATION_FAILED: (
        "the Newton matrix stayed indefinite under the largest Hessian regularisation (or holds NaN): check "
        "the model's second derivatives for NaN, remove redundant or contradictory constraints, or rescale "
        "the variables"
    ),
}


class Stats(NamedTuple):
    iterations: Any  # outer iterations (augmented Lagrangian) or steps (L-BFGS, Adam)
    evaluations: Any  # value-and-gradient evaluations, line-search trials included
    grad_norm: Any  # infinity norm of the projected gradient at the returned point
    violation: Any  # infinity norm of the constraint violation (0 for unconstrained solves)


class Solution(NamedTuple):
    value: Any  # the returned point, same structure as the initial guess
    objective: Any  # objective at ``value`` (for the augmented Lagrangian: f, not the merit)
    state: Any  # solver-specific state to warm-start a later solve (e.g. multipliers)
    stats: Stats
    status: Any  # int32 OptimStatus code


def finite(*arrays) -> jnp.ndarray:
    """True when every entry of every array is finite."""
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in arrays]))
