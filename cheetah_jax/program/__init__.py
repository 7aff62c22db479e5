"""The half-cheetah planning problem, defined once (the seed's formulation).

:class:`Problem` holds the numbers, :class:`Variables` the decision variables, ``CONSTRAINT_GROUPS`` the named
residual groups, :func:`objective` the quadratic cost, :func:`variable_bounds` the physical bounds. Every solver
and the verifier evaluate these same functions, each on its own :mod:`backend <cheetah_jax.program.backend>`.
"""

from cheetah_jax.program.backend import JAX, NUMPY, Backend, object_backend
from cheetah_jax.program import footholds, gaits, nearest_stones, stance
from cheetah_jax.program.bounds import stance_foot_bounds, variable_bounds, with_fixed_contacts
from cheetah_jax.program.constraints import (
    CONSTRAINT_GROUPS,
    ConstraintGroup,
    Kind,
    equality_residuals,
    inequality_residuals,
    row_count,
)
from cheetah_jax.program.cost import cost_terms, objective, quadrature_weights
from cheetah_jax.program.dynamics import body_rates, torque
from cheetah_jax.program.initial_guess import initial_guess
from cheetah_jax.program.problem import FEET, Problem
from cheetah_jax.config.schedule import parse_sequence, sequence_label
from cheetah_jax.program.variables import BODY_STATES, Layout, Variables, contact_per_knot, interval_steps

__all__ = [
    "BODY_STATES", "CONSTRAINT_GROUPS", "FEET", "JAX", "NUMPY", "Backend",
    "ConstraintGroup", "Kind", "Layout", "Problem", "Variables", "body_rates", "contact_per_knot", "cost_terms",
    "equality_residuals", "inequality_residuals", "initial_guess", "interval_steps", "object_backend", "objective",
    "footholds", "gaits", "nearest_stones", "parse_sequence", "row_count", "stance", "quadrature_weights",
    "sequence_label",
    "stance_foot_bounds", "torque",
    "variable_bounds", "with_fixed_contacts",
]
