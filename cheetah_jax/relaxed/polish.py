"""Round the relaxed contacts, then solve the continuous program with those contacts fixed.

Rounding is ``c >= 1/2 -> 1``. The polish is the program itself (no penalty) with the contact entries pinned by
their bounds, solved by the augmented Lagrangian to the planner's tight tolerance from the homotopy's point and
multipliers, so a good relaxed solution needs few iterations. Whether the result is a plan is decided by the
verifier afterwards, never here.
"""

from __future__ import annotations

import jax.numpy as jnp

from cheetah_jax.optim import AlOptions, Multipliers, Solution, augmented_lagrangian
from cheetah_jax.program import Layout, Problem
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
