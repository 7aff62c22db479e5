"""Penalty homotopy on the relaxed contacts, each stage an augmented-Lagrangian solve.

With contacts relaxed to ``c in [0, 1]`` the program is smooth. Stage ``s`` of ``S`` solves

    min_u  f(u) + w_s [ sum_j c_j (1 - c_j) + kappa * complementarity(u) ]   s.t. the program's rows,

with ``w_s`` rising geometrically from ``penalty_start`` to ``penalty_end``: early stages find a smooth
motion with fractional contact, later ones make the concave penalty dominate so contacts settle at 0 or 1
(Mordatch et al. 2012 use the same kind of continuation on contact-invariant costs). Each stage starts from
the previous stage's point and multipliers. The stages run in one ``lax.scan``, so a whole homotopy is one
traced, jit- and vmap-able function.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cheetah_jax.optim import AlOptions, Multipliers
from cheetah_jax.optim.first_order import augmented_lagrangian
from cheetah_jax.program import Problem
from cheetah_jax.relaxed.first_order import transcription as tr


def penalty_schedule(start: float, end: float, stages: int) -> np.ndarray:
    return np.geomspace(start, end, stages)


class Homotopy(NamedTuple):
    u: jnp.ndarray
    multipliers: Multipliers
    non_integrality: jnp.ndarray  # (S,) sum c (1 - c) after each stage
    evaluations: jnp.ndarray  # value-and-gradient evaluations, all stages


def relax(problem: Problem, scale: tr.Scaling, box: tr.Box, u0, weights, complementarity: float,
          options: AlOptions) -> Homotopy:
    """Run the homotopy from ``u0`` over the penalty ``weights`` (S,)."""

    def equalities(u):
        return tr.equalities(problem, scale, u)

    def inequalities(u):
        return tr.inequalities(problem, scale, u)

    def stage(carry, weight):
        u, multipliers = carry

        def objective(u):
            penalty = tr.non_integrality(problem, scale, u)
            if complementarity > 0:
                penalty = penalty + complementarity * tr.complementarity(problem, scale, u)
            return tr.objective(problem, scale, u) + weight * penalty

        sol = augmented_lagrangian.minimize(objective, equalities, inequalities, u, options, box.lower, box.upper,
                                            multipliers)
        report = (tr.non_integrality(problem, scale, sol.value), sol.stats.evaluations)
        return (sol.value, sol.state), report

    multipliers = augmented_lagrangian.initial_multipliers(equalities, inequalities, u0, options.rho0)
    (u, multipliers), (non_integrality, evaluations) = jax.lax.scan(
        stage, (u0, multipliers), jnp.asarray(weights, u0.dtype))
    return Homotopy(u, multipliers, non_integrality, jnp.sum(evaluations))
