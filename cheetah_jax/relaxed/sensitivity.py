"""Gradient of the optimal cost with respect to task and robot parameters, by implicit differentiation.

At a KKT point ``z*(p)`` of ``min f(z; p)`` s.t. ``h(z; p) = 0``, ``g(z; p) <= 0`` (contacts fixed) with
multipliers ``lam``, ``mu`` and a stable active set, differentiating the optimal cost ``J(p) = f(z*(p); p)``
through the implicit function ``z*(p)`` given by the KKT conditions gives

    dJ/dp = df/dp + (grad_z f)^T dz*/dp = df/dp + lam^T dh/dp + mu^T dg/dp,

because ``grad_z f = -J_h^T lam - J_g^T mu`` and the active rows stay at zero: ``J dz*/dp = -d(rows)/dp``
(the envelope theorem). So one reverse pass of the Lagrangian with respect to the :class:`Problem` leaves, at
the solution and its multipliers, gives the gradient for every parameter at once (distance, speed, mass,
inertia, ...). It is as accurate as the KKT point: :func:`refine` first re-solves the fixed-contact program to a
tight tolerance, and its stationarity residual is returned with the gradient.

The refine uses the *physical* bounds (:func:`~cheetah_jax.program.bounds.physical_bounds`), not the tightened
ones the planner searches in: tightening pins some variables to values the task implies (the terminal x to the
distance), which would move the parameter dependence from rows with multipliers into bounds without. Every
tightened bound is implied by the rows, so the optimum is the same.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from cheetah_jax import program
from cheetah_jax.optim import AlOptions, LbfgsOptions, Multipliers, Solution
from cheetah_jax.program import JAX, Layout, Problem, Variables
from cheetah_jax.program.bounds import physical_bounds
from cheetah_jax.relaxed import polish
from cheetah_jax.relaxed import transcription as tr

REFINE = AlOptions(max_outer=40, ctol=1e-9, gtol=1e-9, gtol_start=1e-5, rho0=10.0, rho_growth=3.0, rho_max=1e4,
                   lbfgs=LbfgsOptions(max_iters=3000, memory=20))


@functools.partial(jax.jit, static_argnames="options")
def refine(problem: Problem, scale: tr.Scaling, box: tr.Box, u, multipliers: Multipliers | None = None,
           options: AlOptions = REFINE) -> Solution:
    """The fixed-contact program (contacts of ``u`` rounded) solved tightly from ``u``."""
    if multipliers is None:
        multipliers = Multipliers(jnp.zeros_like(tr.equalities(problem, scale, u)),
                                  jnp.zeros_like(tr.inequalities(problem, scale, u)),
                                  jnp.asarray(options.rho0, u.dtype))
    return polish.polish(problem, scale, box, u, multipliers, options)


def solve_fixed_contacts(problem: Problem, start: Variables, warm: Solution | None = None,
                         options: AlOptions = REFINE) -> tuple[Solution, tr.Scaling]:
    """Refine the plan ``start`` (binary contacts) in the physical bounds; warm-start from ``warm`` if given."""
    scale, box = tr.scaled_bounds(problem, *physical_bounds(problem))
    z = np.asarray(Layout(problem).flatten(start, np), float)
    u = warm.value if warm is not None else scale.to_u(jnp.asarray(z))
    return refine(problem, scale, box, u, None if warm is None else warm.state, options), scale


def lagrangian(problem: Problem, z, multipliers: Multipliers):
    """``f + lam^T h + mu^T g`` at the unscaled point ``z``, as a function of the problem's numbers."""
    v = Layout(problem).unflatten(z)
    return (program.objective(problem, v, JAX)
            + jnp.dot(multipliers.equality, program.equality_residuals(problem, v, JAX))
            + jnp.dot(multipliers.inequality, program.inequality_residuals(problem, v, JAX)))


def cost_gradient(problem: Problem, scale: tr.Scaling, solution: Solution) -> Problem:
    """dJ*/dp for every numeric leaf of ``problem``, at a (refined) solution of the fixed-contact program."""
    z = scale.to_z(solution.value)
    as_arrays = jax.tree.map(lambda leaf: jnp.asarray(leaf, z.dtype), problem)
    return jax.grad(lagrangian)(as_arrays, z, solution.state)
