"""The shared program as flat, scaled functions for the gradient methods.

The first-order solvers work on ``u`` with ``z = center + half * u``, where ``center`` and ``half`` are the midpoint
and half-width of each variable's bounds, :func:`cheetah_jax.program.variable_bounds` (the physical limits
tightened per knot by what the dynamics imply). So every free variable lies in ``[-1, 1]``: forces
in newtons and positions in metres get gradients of one size. A variable pinned by its bounds (a fixed contact)
keeps ``half = 1`` and a zero-width box.

Residuals, objective and bounds are those of :mod:`cheetah_jax.program` evaluated with the JAX backend; this
module only adds the two homotopy terms on the relaxed contacts ``c in [0, 1]``:

* non-integrality ``sum_j c_j (1 - c_j)``, zero exactly at binary contacts;
* complementarity ``sum_{k,i} (F^i_{n,k} / m g) (gap^i_k / M_h + |Pdot^i_k|^2 / M_v^2)``: a foot pushing on the
  ground should touch it and stand still; zero for every plan that satisfies the big-M rows with binary c.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from cheetah_jax import program
from cheetah_jax.program import JAX, Layout, Problem


class Scaling(NamedTuple):
    center: jnp.ndarray
    half: jnp.ndarray

    def to_z(self, u):
        return self.center + self.half * u

    def to_u(self, z):
        return (z - self.center) / self.half


class Box(NamedTuple):
    lower: jnp.ndarray
    upper: jnp.ndarray


def scaled_bounds(problem: Problem) -> tuple[Scaling, Box]:
    """Scaling from the tightened :func:`~cheetah_jax.program.variable_bounds`, and the box in scaled units
    (computed on the host)."""
    lower, upper = program.variable_bounds(problem)
    layout = Layout(problem)
    lo = np.asarray(layout.flatten(lower, np), float)
    hi = np.asarray(layout.flatten(upper, np), float)
    width = hi - lo
    half = np.where(width > 0, width / 2, 1.0)
    center = (lo + hi) / 2
    scale = Scaling(jnp.asarray(center), jnp.asarray(half))
    return scale, Box(jnp.asarray((lo - center) / half), jnp.asarray((hi - center) / half))


def pin_contacts(problem: Problem, scale: Scaling, box: Box, contact):
    """The box with the contact entries pinned to ``contact`` (any array of the contact shape)."""
    where = Layout(problem).slices["contact"]
    pinned = (jnp.ravel(contact) - scale.center[where]) / scale.half[where]
    return Box(box.lower.at[where].set(pinned), box.upper.at[where].set(pinned))


def variables(problem: Problem, scale: Scaling, u) -> program.Variables:
    return Layout(problem).unflatten(scale.to_z(u))


def objective(problem: Problem, scale: Scaling, u):
    return program.objective(problem, variables(problem, scale, u), JAX)


def equalities(problem: Problem, scale: Scaling, u):
    return program.equality_residuals(problem, variables(problem, scale, u), JAX)


def inequalities(problem: Problem, scale: Scaling, u):
    return program.inequality_residuals(problem, variables(problem, scale, u), JAX)


def non_integrality(problem: Problem, scale: Scaling, u):
    c = variables(problem, scale, u).contact
    return jnp.sum(c * (1.0 - c))


def complementarity(problem: Problem, scale: Scaling, u):
    v = variables(problem, scale, u)
    nx, ny = problem.terrain.normal(v.foot_pos[..., 0], JAX)
    normal_force = (v.force[..., 0] * nx + v.force[..., 1] * ny) / problem.body_weight
    gap = (v.foot_pos[..., 1] - problem.terrain.height(v.foot_pos[..., 0], JAX)) / problem.big_m_height
    speed = jnp.sum(v.foot_vel ** 2, axis=-1) / problem.big_m_velocity ** 2
    return jnp.sum(jnp.maximum(normal_force, 0.0) * (gap + speed))
