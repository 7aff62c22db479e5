"""First-order optimisers: projected L-BFGS (:mod:`lbfgs`), projected Adam (:mod:`adam`), both inside an augmented
Lagrangian (:mod:`augmented_lagrangian`), with the box projections of :mod:`box`."""
