"""Our own gradient-based optimisers in JAX: pure functions, ``lax`` loops, jit- and vmap-able.

- :mod:`lbfgs`: projected L-BFGS with a backtracking Armijo line search;
- :mod:`adam`: projected Adam;
- :mod:`augmented_lagrangian`: equality and inequality constraints around either of them;
- :mod:`solution`: the ``Solution`` every solver returns and its ``OptimStatus`` codes.
"""

from cheetah_jax.optim.adam import AdamOptions
from cheetah_jax.optim.augmented_lagrangian import AlOptions, Multipliers
from cheetah_jax.optim.lbfgs import LbfgsOptions
from cheetah_jax.optim.solution import OptimStatus, Solution, Stats

__all__ = ["AdamOptions", "AlOptions", "LbfgsOptions", "Multipliers", "OptimStatus", "Solution", "Stats"]
