"""Box bounds ``lower <= x <= upper`` handled by projection.

``P(x) = clip(x, lower, upper)``. The stationarity measure of ``min f(x)`` on the box is the
projected-gradient step ``x - P(x - grad f(x))``: it is zero exactly at first-order (KKT) points
of the box-constrained problem, and equals the gradient away from active bounds.
"""

from __future__ import annotations

import jax.numpy as jnp


def project(x, lower, upper):
    return jnp.clip(x, lower, upper)


def projected_gradient(x, g, lower, upper):
    return x - project(x - g, lower, upper)


def free_mask(x, g, lower, upper):
    """False where a bound is active and the gradient pushes further into it."""
    pinned_low = (x <= lower) & (g > 0)
    pinned_high = (x >= upper) & (g < 0)
    return ~(pinned_low | pinned_high)


def unbounded_like(x):
    return jnp.full_like(x, -jnp.inf), jnp.full_like(x, jnp.inf)


def resolve_box(x0, lower=None, upper=None):
    """Bounds broadcast to ``x0`` (``None`` = unbounded) and ``x0`` projected into them."""
    default_low, default_high = unbounded_like(x0)
    lower = default_low if lower is None else jnp.broadcast_to(lower, x0.shape)
    upper = default_high if upper is None else jnp.broadcast_to(upper, x0.shape)
    return lower, upper, project(x0, lower, upper)
