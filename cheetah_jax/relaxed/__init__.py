"""The relaxed planner: contacts relaxed to [0, 1], a homotopy that drives them back to {0, 1}, in JAX.

Each pipeline has its folder, here and in :mod:`cheetah_jax.optim`: ``second_order/`` and ``first_order/``; what
both use is at the top (:mod:`multistart`, :mod:`search`).

The default pipeline (``[solver.relaxed] inner = "newton"``), :mod:`second_order`:

1. :mod:`staged`: the shared program (:mod:`cheetah_jax.program`, JAX backend) in stage order for the banded
   interior point (:mod:`cheetah_jax.optim.second_order.interior_point`), its contacts variables in [0, 1]
   (relaxed) or parameters (fixed), the task's numbers traced so one compile serves every task of a structure.
2. :mod:`newton_homotopy`: stages ``min f + w_s sum c (1 - c)`` s.t. the program's rows (and, for the Scholtes
   continuation, contact products ``<= tau_s``), each an interior-point solve warm-started from the last.
3. :mod:`schedule_search`: the relaxation's roundings and their flips, priced by its multipliers, re-solved with
   the contacts pinned (:mod:`fixed_contact`), then a local search that solves every one-flip neighbour of the
   best certified schedule (and two-flip moves) before it stops; the best certified plan wins.

The first-order pipeline (``inner = "lbfgs"`` or ``"adam"``), :mod:`first_order`, one traced function per start
(:func:`planner.solve_start`): :mod:`transcription` (variables scaled to their bounds), :mod:`homotopy`
(augmented-Lagrangian stages), :mod:`polish` (rounded contacts, augmented Lagrangian, SQP and Gauss-Newton steps
on the sparse Jacobian of :mod:`sparse_jacobian`).

:mod:`multistart` makes the seeded starts of both, :mod:`search` runs them and certifies every candidate with
:func:`cheetah_jax.verify.verify_variables`. :mod:`sensitivity` differentiates the optimal cost with respect to
task and robot numbers from the interior point's multipliers.
"""
