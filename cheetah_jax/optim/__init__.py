"""Our own optimisers in JAX: pure functions, ``lax`` loops, jit- and vmap-able.

- :mod:`first_order`: projected L-BFGS (:mod:`~first_order.lbfgs`, backtracking Armijo line search), projected
  Adam (:mod:`~first_order.adam`), and the augmented Lagrangian around either
  (:mod:`~first_order.augmented_lagrangian`);
- :mod:`second_order`: the banded primal-dual interior point (:mod:`~second_order.interior_point`);
- :mod:`solution`: the ``Solution`` every solver returns and its ``OptimStatus`` codes.
"""

from cheetah_jax.optim.first_order.adam import AdamOptions
from cheetah_jax.optim.first_order.augmented_lagrangian import AlOptions, Multipliers
from cheetah_jax.optim.first_order.lbfgs import LbfgsOptions
from cheetah_jax.optim.solution import OptimStatus, Solution, Stats

__all__ = ["AdamOptions", "AlOptions", "LbfgsOptions", "Multipliers", "OptimStatus", "Solution", "Stats"]
