"""The planners: exact mixed-integer solvers, the fixed-schedule and enumeration NLPs, the relaxed planner's
entry and its Ipopt peer.

:mod:`~cheetah_jax.solvers.run` holds the registry and :func:`~cheetah_jax.solvers.run.run_solver`, which runs,
records and certifies a solve; :mod:`~cheetah_jax.solvers.output` the typed results and
:mod:`~cheetah_jax.solvers.status` the plan status. This module imports nothing, so that the plan file format
can use those types without loading any solver.
"""
