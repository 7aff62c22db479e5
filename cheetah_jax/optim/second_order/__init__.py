"""The second-order optimiser: a primal-dual interior point (:mod:`interior_point`) with exact Hessians, whose
Newton steps are banded by the stage structure (:mod:`stages`) and factorised blockwise (:mod:`kkt_banded`)."""
