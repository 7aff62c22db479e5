"""Gradient of the optimal cost with respect to task and robot parameters, by implicit differentiation.

At a KKT point ``z*(p)`` of ``min f(z; p)`` s.t. ``h(z; p) = 0``, ``g(z; p) <= 0`` (contacts fixed) with
multipliers ``y``, ``lam`` and a stable active set, differentiating the optimal cost ``J(p) = f(z*(p); p)``
through the implicit function ``z*(p)`` given by the KKT conditions gives

    dJ/dp = df/dp + (grad_z f)^T dz*/dp = df/dp + y^T dh/dp + lam^T dg/dp,

because ``grad_z f = -J_h^T y - J_g^T lam`` and the active rows stay at zero: ``J dz*/dp = -d(rows)/dp``
(the envelope theorem). So no linear solve is needed beyond the interior point's own Newton steps: its
multipliers at the solution are the whole sensitivity, and one reverse pass of the Lagrangian with respect to
the :class:`Problem` leaves gives the gradient for every parameter at once (distance, speed, mass, inertia, ...).
It is as accurate as the KKT point: :func:`refine` re-solves the fixed-contact program with the interior point
(:mod:`cheetah_jax.relaxed.second_order.fixed_contact`, banded Newton steps) to a tight tolerance from the plan.

The refine uses the *physical* bounds (:func:`~cheetah_jax.program.bounds.physical_bounds`), not the tightened
ones the planner searches in: tightening pins some variables to values the task implies (the terminal x to the
distance), which would move the parameter dependence from rows with multipliers into bounds without. Every
tightened bound is implied by the rows, so the optimum is the same. The bounds that pin a schedule's rows
(a swinging foot's zero force, a standing foot's zero speed and ground height) do not depend on the numbers
differentiated here; bounds that do (the robot's limits) are taken as constants, so a limit that is active at
the optimum contributes nothing to the gradient of its own number.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cheetah_jax import program
from cheetah_jax.optim.second_order import interior_point
from cheetah_jax.optim.second_order.interior_point import IpOptions, StagedNlp
from cheetah_jax.optim.solution import Solution
from cheetah_jax.program import JAX, Problem, Variables
from cheetah_jax.program.bounds import physical_bounds
from cheetah_jax.relaxed.second_order import fixed_contact, staged
from cheetah_jax.relaxed.second_order.staged import FixedParams

REFINE = fixed_contact.FIXED_CONTACT_OPTIONS._replace(tol=1e-10, constr_viol_tol=1e-10, max_iter=1000)


class Refined(NamedTuple):
    """A plan's fixed-contact program solved tightly: the interior point's solution and the pinned contacts."""

    solution: Solution  # stage-ordered (staged.fixed_program); multipliers in .state
    contact: np.ndarray

    @property
    def objective(self) -> float:
        return float(self.solution.objective)


@functools.partial(jax.jit, static_argnames=("nlp", "options"))
def _solve(nlp: StagedNlp, problem: Problem, x0, contact, lower, upper, options: IpOptions) -> Solution:
    return interior_point.solve(nlp, x0, FixedParams(problem, contact), options, bounds=(lower, upper))


def refine(problem: Problem, plan: Variables, warm: Refined | None = None, options: IpOptions = REFINE) -> Refined:
    """The fixed-contact program of ``plan``'s (binary) contacts, solved from ``plan`` (or ``warm``'s point) in the
    physical bounds."""
    sp = staged.fixed_program(problem)
    contact = np.asarray(plan.contact, float)
    lower, upper = fixed_contact.schedule_bounds(sp, problem, contact, physical_bounds(problem))
    x0 = warm.solution.value if warm is not None else sp.to_x(plan)
    solution = _solve(sp.nlp, staged.numeric(problem), jnp.asarray(x0), jnp.asarray(contact), jnp.asarray(lower),
                      jnp.asarray(upper), options)
    return Refined(solution, contact)


def lagrangian(problem: Problem, z, y, lam):
    """``f + y^T h + lam^T g`` at the unscaled flat point ``z``, as a function of the problem's numbers."""
    v = program.Layout(problem).unflatten(z)
    return (program.objective(problem, v, JAX) + jnp.dot(y, program.equality_residuals(problem, v, JAX))
            + jnp.dot(lam, program.inequality_residuals(problem, v, JAX)))


def cost_gradient(problem: Problem, refined: Refined) -> Problem:
    """dJ*/dp for every numeric leaf of ``problem``, at a refined solution of the fixed-contact program."""
    sp = staged.fixed_program(problem)
    v = sp.to_variables(np.asarray(refined.solution.value), refined.contact)
    z = jnp.asarray(program.Layout(problem).flatten(v, np))
    state = refined.solution.state
    return jax.grad(lagrangian)(staged.numeric(problem), z, state.y, state.lam)
