"""cheetah-jax: plan half-cheetah gaits with mixed-integer contact, relax them in JAX, learn from the plans.

The planning problem is defined once, in :mod:`cheetah_jax.program`; the exact solvers
(:mod:`cheetah_jax.solvers`), the relaxed planner and the verifier (:mod:`cheetah_jax.verify`) all evaluate
that one definition.
"""

__version__ = "0.1.0"
