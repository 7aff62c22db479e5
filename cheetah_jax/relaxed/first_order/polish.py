"""Round the relaxed contacts, then solve the continuous program with those contacts fixed.

Rounding is ``c >= 1/2 -> 1``. The polish is the program itself (no penalty) with the contact entries pinned by
their bounds, solved by the augmented Lagrangian to the planner's tight tolerance from the homotopy's point and
multipliers, so a good relaxed solution needs few iterations; :func:`sqp_polish` then takes SQP steps on its
active rows (first-order methods converge slowly in the last digits of the cost) and :func:`project_feasible`
removes the last violation. Whether the result is a plan is decided by the verifier afterwards, never here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cheetah_jax.optim import AlOptions, Multipliers, Solution
from cheetah_jax.optim.first_order import augmented_lagrangian
from cheetah_jax.program import Layout, Problem
from cheetah_jax.relaxed.first_order import sparse_jacobian as sj
from cheetah_jax.relaxed.first_order import transcription as tr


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


def sqp_polish(problem: Problem, scale: tr.Scaling, box: tr.Box, u, inequality_multipliers, pattern: sj.Pattern,
               steps: int, cg_iterations: int = 200, active_tol: float = 1e-6, regularization: float = 1e-3,
               max_step: float = 0.1):
    """Equality-constrained SQP steps on the active rows, with the cost's own (diagonal) Hessian.

    The cost (:mod:`cheetah_jax.program.cost`) is a weighted sum of squares of single variables, so its Hessian
    ``D`` is diagonal and one Hessian-vector product with ones gives it. Each step solves the QP
    ``min 1/2 d^T W d + grad f^T d`` s.t. ``J_A d = -r_A`` with ``W = D + regularization``, through its
    multipliers: ``(J_A W^-1 J_A^T) lam = r_A - J_A W^-1 grad f`` (sparse CG), ``d = -W^-1 (grad f + J_A^T lam)``.
    A fixed point (``d = 0``) is a KKT point whatever ``W`` is; leaving the constraints' curvature out of ``W``
    only slows convergence. Active rows ``A``: every equality, and the inequalities that are violated, or within
    ``active_tol`` of active with a non-negative multiplier (from the augmented Lagrangian at the start, then from
    the last step), so that a bound row the QP wants to leave is released. Variables at a bound stay put, and a
    step is shortened to at most ``max_step`` (scaled units) in every variable.
    """
    n_eq = tr.equalities(problem, scale, u).shape[0]

    def residual(u):
        return constraint_residual(problem, scale, u)

    def cost(u):
        return tr.objective(problem, scale, u)

    hessian_diag = jax.jvp(jax.grad(cost), (u,), (jnp.ones_like(u),))[1]
    weight = hessian_diag + regularization

    def step(carry, _):
        u, multipliers = carry
        r = residual(u)
        g = r[n_eq:]
        keep = (g > active_tol) | ((g > -active_tol) & (multipliers[n_eq:] >= 0))
        rows = jnp.concatenate([jnp.ones(n_eq, bool), keep])
        cols = (u > box.lower) & (u < box.upper)
        values = jnp.where(rows[pattern.rows] & cols[pattern.cols], sj.jacobian_values(residual, u, pattern), 0.0)
        jmul, jtmul = sj.products(values, pattern)
        gradient = jnp.where(cols, jax.grad(cost)(u), 0.0)
        r = jnp.where(rows, r, 0.0)
        schur_diag = jax.ops.segment_sum(values ** 2 / weight[pattern.cols], pattern.rows,
                                         num_segments=pattern.shape[0])
        live = schur_diag > 0  # a row with no free variable left cannot be moved: leave it out
        lam = sj.conjugate_gradient(lambda w: jnp.where(live, jmul(jtmul(w) / weight), 0.0),
                                    jnp.where(live, r - jmul(gradient / weight), 0.0),
                                    jnp.where(live, 1.0 / jnp.where(live, schur_diag, 1.0), 0.0), cg_iterations)
        du = -jnp.where(cols, (gradient + jtmul(lam)) / weight, 0.0)
        du = du * jnp.minimum(1.0, max_step / jnp.maximum(jnp.max(jnp.abs(du)), 1e-30))
        return (jnp.clip(u + du, box.lower, box.upper), jnp.where(rows, lam, 0.0)), None

    start = jnp.concatenate([jnp.zeros(n_eq, u.dtype), inequality_multipliers])
    (u, multipliers), _ = jax.lax.scan(step, (u, start), None, length=steps)
    return u, multipliers
