"""The relaxed planner: contacts relaxed to [0, 1], a penalty homotopy, our own gradient methods, in JAX.

Pipeline of one start (:func:`planner.solve_start`, one traced function; jit- and vmap-able):

1. :mod:`transcription`: the shared program (:mod:`cheetah_jax.program`, JAX backend) on variables scaled to
   their bounds, ``u in [-1, 1]``; contacts continuous.
2. :mod:`homotopy`: stages ``min f + w_s sum c (1 - c)`` s.t. the program's rows, ``w_s`` geometric, each an
   augmented-Lagrangian solve (:mod:`cheetah_jax.optim`) with L-BFGS or Adam inside, warm-started.
3. :mod:`polish`: contacts rounded at 1/2 and pinned; the continuous program polished by the augmented
   Lagrangian, then by SQP steps on its active rows, then projected onto the constraints by Gauss-Newton steps
   (both on the sparse Jacobian of :mod:`sparse_jacobian`).

:mod:`multistart` makes the seeded starts, :mod:`search` runs a batch (vmapped over starts, and over tasks by
:func:`search.plan_tasks`), verifies every candidate with :func:`cheetah_jax.verify.verify_variables` and keeps the best
certified one. :mod:`sensitivity` differentiates the optimal cost with respect to task and robot numbers.
"""
