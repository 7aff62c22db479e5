"""Projected L-BFGS with a backtracking Armijo line search, as one ``lax.while_loop``.

Minimises a smooth ``f : R^n -> R`` on the box ``lower <= x <= upper`` (either may be
infinite). Each iteration:

1. direction ``d = -H g`` from the two-loop recursion over the last ``memory`` pairs
   ``s_i = x_{i+1} - x_i``, ``y_i = g_{i+1} - g_i`` with initial scaling
   ``H_0 = (s^T y / y^T y) I`` (Nocedal & Wright, Alg. 7.4), computed on the free
   variables (those whose bound is not active with the gradient pushing into it) and
   replaced by ``-g`` on the free set if it is not a descent direction;
2. projected backtracking: ``x(a) = P(x + a d)``, ``a = a0 beta^j`` until
   ``f(x(a)) <= f(x) + c1 g^T (x(a) - x)`` (Kim, Sra & Dhillon 2010 use the same
   projected Armijo rule for their box-constrained quasi-Newton method);
3. the pair is kept only if ``s^T y > eps y^T y`` so that ``H`` stays positive definite.

It stops when the projected gradient ``||x - P(x - g)||_inf <= gtol`` (converged), when the
relative decrease of ``f`` falls below ``ftol`` (converged), on a failed line search, on a
non-finite value, or after ``max_iters`` iterations.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from cheetah_jax.optim.first_order.box import free_mask, project, projected_gradient, resolve_box
from cheetah_jax.optim.solution import OptimStatus, Solution, Stats


class LbfgsOptions(NamedTuple):
    max_iters: Any = 500
    memory: int = 10  # static: number of stored (s, y) pairs
    gtol: Any = 1e-6  # projected-gradient infinity norm
    ftol: Any = 0.0  # relative decrease (f_old - f_new) / max(1, |f|); 0 disables it
    c1: float = 1e-4  # Armijo sufficient-decrease constant
    shrink: float = 0.5  # backtracking factor
    max_backtracks: int = 40
    max_first_step: float = 1.0  # infinity-norm length of the first (steepest-descent) step


class _State(NamedTuple):
    x: Any
    f: Any
    g: Any
    s: Any  # (memory, n), oldest first
    y: Any
    rho: Any  # (memory,), 0 for empty slots
    iteration: Any
    evaluations: Any
    status: Any
    done: Any


def _two_loop(g, s, y, rho):
    def backward(q, pair):
        s_i, y_i, rho_i = pair
        alpha = rho_i * jnp.dot(s_i, q)
        return q - alpha * y_i, alpha

    q, alphas = jax.lax.scan(backward, g, (s, y, rho), reverse=True)
    s_new, y_new = s[-1], y[-1]
    yy = jnp.dot(y_new, y_new)
    gamma = jnp.where(rho[-1] > 0, jnp.dot(s_new, y_new) / jnp.where(yy > 0, yy, 1.0), 1.0)

    def forward(r, pair):
        s_i, y_i, rho_i, alpha = pair
        beta = rho_i * jnp.dot(y_i, r)
        return r + s_i * (alpha - beta), None

    r, _ = jax.lax.scan(forward, gamma * q, (s, y, rho, alphas))
    return -r


def minimize(fun, x0, options: LbfgsOptions = LbfgsOptions(), lower=None, upper=None) -> Solution:
    """Minimise ``fun`` (flat array -> scalar) from ``x0`` on the box; jit- and vmap-able."""
    value_and_grad = jax.value_and_grad(fun)
    lower, upper, x0 = resolve_box(x0, lower, upper)
    f0, g0 = value_and_grad(x0)
    n, m = x0.shape[0], options.memory
    zeros = jnp.zeros((m, n), x0.dtype)
    init = _State(
        x0, f0, g0, zeros, zeros, jnp.zeros((m,), x0.dtype),
        jnp.int32(0), jnp.int32(1), jnp.int32(OptimStatus.MAX_ITERATIONS), jnp.bool_(False),
    )

    def first_check(state):
        pg = jnp.max(jnp.abs(projected_gradient(state.x, state.g, lower, upper)))
        bad = ~(jnp.isfinite(state.f) & jnp.all(jnp.isfinite(state.g)))
        status = jnp.where(bad, OptimStatus.NONFINITE,
                           jnp.where(pg <= options.gtol, OptimStatus.CONVERGED, state.status))
        return state._replace(status=jnp.int32(status), done=bad | (pg <= options.gtol))

    def step(state):
        free = free_mask(state.x, state.g, lower, upper)
        g_free = jnp.where(free, state.g, 0.0)
        d = jnp.where(free, _two_loop(g_free, state.s, state.y, state.rho), 0.0)
        slope = jnp.dot(g_free, d)
        d = jnp.where(slope < 0, d, -g_free)
        no_history = state.rho[-1] == 0
        g_size = jnp.max(jnp.abs(g_free))
        a0 = jnp.where(no_history, jnp.minimum(1.0, options.max_first_step / jnp.where(g_size > 0, g_size, 1.0)), 1.0)

        def trial(a):
            x_new = project(state.x + a * d, lower, upper)
            f_new, g_new = value_and_grad(x_new)
            return x_new, f_new, g_new

        def needs_backtrack(carry):
            j, a, x_new, f_new, _ = carry
            armijo = f_new <= state.f + options.c1 * jnp.dot(state.g, x_new - state.x)
            return (j < options.max_backtracks) & ~(armijo & jnp.isfinite(f_new))

        def backtrack(carry):
            j, a, *_ = carry
            a = a * options.shrink
            return (j + 1, a, *trial(a))

        j, _, x_new, f_new, g_new = jax.lax.while_loop(needs_backtrack, backtrack, (jnp.int32(0), a0, *trial(a0)))
        accepted = (f_new <= state.f + options.c1 * jnp.dot(state.g, x_new - state.x)) & jnp.isfinite(f_new)
        s_k, y_k = x_new - state.x, g_new - state.g
        sy = jnp.dot(s_k, y_k)
        keep = accepted & (sy > 1e-10 * jnp.dot(y_k, y_k))
        roll = lambda a, v: jnp.where(keep, jnp.concatenate([a[1:], v[None]], axis=0), a)
        s_hist, y_hist = roll(state.s, s_k), roll(state.y, y_k)
        rho = roll(state.rho, 1.0 / jnp.where(keep, sy, 1.0))

        x_new = jnp.where(accepted, x_new, state.x)
        f_keep = jnp.where(accepted, f_new, state.f)
        g_keep = jnp.where(accepted, g_new, state.g)
        pg = jnp.max(jnp.abs(projected_gradient(x_new, g_keep, lower, upper)))
        decrease = (state.f - f_keep) / jnp.maximum(1.0, jnp.abs(f_keep))
        nonfinite = ~jnp.all(jnp.isfinite(g_keep))
        converged = accepted & ((pg <= options.gtol) | (decrease <= options.ftol))
        iteration = state.iteration + 1
        status = jnp.select(
            [nonfinite, converged, ~accepted, iteration >= options.max_iters],
            [OptimStatus.NONFINITE, OptimStatus.CONVERGED, OptimStatus.LINE_SEARCH_FAILED, OptimStatus.MAX_ITERATIONS],
            state.status,
        )
        done = nonfinite | converged | ~accepted
        return _State(
            x_new, f_keep, g_keep, s_hist, y_hist, rho, iteration,
            state.evaluations + j + 1, jnp.int32(status), done,
        )

    final = jax.lax.while_loop(
        lambda st: (~st.done) & (st.iteration < options.max_iters), step, first_check(init)
    )
    pg = jnp.max(jnp.abs(projected_gradient(final.x, final.g, lower, upper)))
    stats = Stats(final.iteration, final.evaluations, pg, jnp.zeros((), x0.dtype))
    return Solution(final.x, final.f, None, stats, final.status)
