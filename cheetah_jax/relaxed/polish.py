"""Round the relaxed contacts, then solve the continuous program with those contacts fixed.

Rounding is ``c >= 1/2 -> 1``. The polish is the program itself (no penalty) with the contact entries pinned by
their bounds, solved by the augmented Lagrangian to the planner's tight tolerance from the homotopy's point and
multipliers, so a good relaxed solution needs few iterations. Whether the result is a plan is decided by the
verifier afterwards, never here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cheetah_jax.optim import AlOptions, Multipliers, Solution, augmented_lagrangian
from cheetah_jax.program import Layout, Problem
from cheetah_jax.relaxed import sparse_jacobian as sj
from cheetah_jax.relaxed import transcription as tr


def rounded_contacts(problem: Problem, scale: tr.Scaling, u):
    return jnp.where(tr.variables(problem, scale, u).contact >= 0.5, 1.0, 0.0)


def polish(problem: Problem, scale: tr.Scaling, box: tr.Box, u, multipliers: Multipliers,
           options: AlOptions) -> Solution:
    contact = rounded_contacts(problem, scale, u)
    pinned = tr.pin_contacts(problem, scale, box, contact)
    where = Layout(problem).slices["contact"]
    u = u.at[where].set(pinned.lower[where])
    return augmented_lagrangian.minimize(
        lambda u: tr.objective(problem, scale, u),
        lambda u: tr.equalities(problem, scale, u),
        lambda u: tr.inequalities(problem, scale, u),
        u, options, pinned.lower, pinned.upper, multipliers)


def constraint_residual(problem: Problem, scale: tr.Scaling, u):
    """Equality rows then inequality rows, one vector."""
    return jnp.concatenate([tr.equalities(problem, scale, u), tr.inequalities(problem, scale, u)])


def project_feasible(problem: Problem, scale: tr.Scaling, box: tr.Box, u, pattern: sj.Pattern, steps: int,
                     cg_iterations: int = 200, active_tol: float = 1e-6, damping: float = 1e-12):
    """Gauss-Newton projection onto the constraint set: ``steps`` least-squares corrections of the violation.

    Rows taken: all equalities, and the inequalities within ``active_tol`` of active or violated, each driven to
    zero; variables at a bound (pinned contacts among them) stay put. Each step solves
    ``min ||du||`` s.t. ``J du = -r`` approximately, as damped least squares on the sparse Jacobian
    (:mod:`sparse_jacobian`), and clips to the box. Near a feasible point it converges fast, so the first-order
    polish only has to get close; ``pattern`` is the structural pattern of :func:`constraint_residual`.
    """
    n_eq = tr.equalities(problem, scale, u).shape[0]

    def residual(u):
        return constraint_residual(problem, scale, u)

    def step(u, _):
        r = residual(u)
        rows = jnp.concatenate([jnp.ones(n_eq, bool), r[n_eq:] > -active_tol])
        cols = (u > box.lower) & (u < box.upper)
        values = sj.jacobian_values(residual, u, pattern)
        values = jnp.where(rows[pattern.rows] & cols[pattern.cols], values, 0.0)
        du = sj.least_squares_step(values, pattern, jnp.where(rows, r, 0.0), damping, cg_iterations)
        return jnp.clip(u + du, box.lower, box.upper), None

    u, _ = jax.lax.scan(step, u, None, length=steps)
    return u
