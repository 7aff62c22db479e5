"""The relaxed planner's first-order pipeline (``[solver.relaxed] inner = "lbfgs"`` or ``"adam"``): variables
scaled to their bounds (:mod:`transcription`), augmented-Lagrangian homotopy stages (:mod:`homotopy`), rounding
and polish (:mod:`polish`, on the sparse Jacobian of :mod:`sparse_jacobian`), one traced function per start
(:mod:`planner`), on the optimisers of :mod:`cheetah_jax.optim.first_order`."""
