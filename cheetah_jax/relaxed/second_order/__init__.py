"""The relaxed planner's second-order pipeline (``[solver.relaxed] inner = "newton"``, the default): the program in
stage order (:mod:`staged`), the homotopy as interior-point stages (:mod:`newton_homotopy`), the schedule search
(:mod:`schedule_search`) of fixed-contact solves (:mod:`fixed_contact`), and the cost's sensitivities from the
multipliers (:mod:`sensitivity`), on the interior point of :mod:`cheetah_jax.optim.second_order`."""
