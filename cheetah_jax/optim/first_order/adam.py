"""Projected Adam (Kingma & Ba 2015) as one ``lax.while_loop``.

With gradient ``g_t``: ``m_t = b1 m + (1 - b1) g``, ``v_t = b2 v + (1 - b2) g^2``,
``x_{t+1} = P(x_t - lr * mhat / (sqrt(vhat) + eps))`` where ``mhat = m_t / (1 - b1^t)``,
``vhat = v_t / (1 - b2^t)`` and ``P`` projects on the box. The step size decays as
``lr_t = lr / (1 + t / decay_steps)`` (``decay_steps = inf`` keeps it constant) so that the
iterates settle instead of oscillating at the ``lr`` scale.

It stops when the projected gradient ``||x - P(x - g)||_inf <= gtol`` (converged), on a
non-finite value, or after ``max_iters`` steps. Adam is not a descent method: the point
returned is the last iterate, not the best one seen.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from cheetah_jax.optim.first_order.box import project, projected_gradient, resolve_box
from cheetah_jax.optim.solution import OptimStatus, Solution, Stats


class AdamOptions(NamedTuple):
    max_iters: Any = 2000
    learning_rate: Any = 1e-2
    b1: float = 0.9
    b2: float = 0.999
    eps: float = 1e-8
    decay_steps: float = float("inf")
    gtol: Any = 1e-6


class _State(NamedTuple):
    x: Any
    f: Any
    g: Any
    m: Any
    v: Any
    iteration: Any
    status: Any


def minimize(fun, x0, options: AdamOptions = AdamOptions(), lower=None, upper=None) -> Solution:
    """Minimise ``fun`` (flat array -> scalar) from ``x0`` on the box; jit- and vmap-able."""
    value_and_grad = jax.value_and_grad(fun)
    lower, upper, x0 = resolve_box(x0, lower, upper)
    f0, g0 = value_and_grad(x0)
    zeros = jnp.zeros_like(x0)

    def stationary(x, g):
        return jnp.max(jnp.abs(projected_gradient(x, g, lower, upper))) <= options.gtol

    def running(st):
        return st.status == OptimStatus.MAX_ITERATIONS

    def step(st):
        t = st.iteration + 1
        m = options.b1 * st.m + (1 - options.b1) * st.g
        v = options.b2 * st.v + (1 - options.b2) * st.g**2
        m_hat = m / (1 - options.b1**t)
        v_hat = v / (1 - options.b2**t)
        lr = options.learning_rate / (1.0 + t / options.decay_steps)
        x = project(st.x - lr * m_hat / (jnp.sqrt(v_hat) + options.eps), lower, upper)
        f, g = value_and_grad(x)
        bad = ~(jnp.isfinite(f) & jnp.all(jnp.isfinite(g)))
        status = jnp.select(
            [bad, stationary(x, g)], [OptimStatus.NONFINITE, OptimStatus.CONVERGED], OptimStatus.MAX_ITERATIONS
        )
        return _State(x, f, g, m, v, t, jnp.int32(status))

    first_status = jnp.where(stationary(x0, g0), OptimStatus.CONVERGED, OptimStatus.MAX_ITERATIONS)
    init = _State(x0, f0, g0, zeros, zeros, jnp.int32(0), jnp.int32(first_status))
    final = jax.lax.while_loop(lambda st: running(st) & (st.iteration < options.max_iters), step, init)
    pg = jnp.max(jnp.abs(projected_gradient(final.x, final.g, lower, upper)))
    stats = Stats(final.iteration, final.iteration + 1, pg, jnp.zeros((), x0.dtype))
    return Solution(final.x, final.f, None, stats, final.status)
