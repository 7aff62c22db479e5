"""SCIP: global spatial branch-and-bound on the whole mixed-integer program, with a proven dual bound.

The program of :mod:`cheetah_jax.program` is handed to SCIP as the MINLP

    min_z  t   s.t.   f(z) <= t,
                      r_e(z) = 0   for every equality group,   r_i(z) <= 0   for every inequality group,
                      l <= z <= u,  contact bits in {0, 1},

where every residual is evaluated once on PySCIPOpt expressions (the object backend, with SCIP's own
``sin``/``cos``), so SCIP sees the exact rows the verifier checks. SCIP wants a linear objective, hence the
epigraph variable ``t``. SCIP bounds the nonconvex rows (bilinear rotation dynamics ``h (p - r) x F``,
trigonometric kinematics ``R(theta)(p - r)``) by convex relaxations refined by spatial branching, so its dual
bound is a valid lower bound on the cost of every plan and ``gap = |primal - dual| / min(|primal|, |dual|)``
(SCIP's definition) is a proof of quality.

A start plan (from any solver) is offered as a complete solution; when SCIP rejects it as infeasible at its
tolerances, its contact bits are offered again as a partial solution, which SCIP's completion heuristic
extends by solving the remaining continuous problem. ``info["start"]`` says which of the two happened.
"""

from __future__ import annotations

import math
import time
import traceback
from typing import Any

import numpy as np
import pyscipopt

from cheetah_jax.status import Status

GUARANTEE = "global (spatial branch-and-bound: the dual bound is proven, the gap is a certificate)"

_LIMIT_STATUSES = frozenset({
    "timelimit", "nodelimit", "totalnodelimit", "stallnodelimit", "memlimit", "sollimit", "bestsollimit",
    "restartlimit", "userinterrupt",
})
_INFINITY = 1e20


def map_status(scip_status: str, has_solution: bool) -> Status:
    """Our status for SCIP's: proven (within the gap limit), limit hit (with or without incumbent), infeasible."""
    if scip_status in ("optimal", "gaplimit"):
        return Status.OPTIMAL
    if scip_status == "infeasible":
        return Status.INFEASIBLE
    if scip_status in _LIMIT_STATUSES:
        return Status.TIME_LIMIT if has_solution else Status.NO_SOLUTION
    return Status.ERROR  # unbounded, inforunbd, unknown: impossible for a bounded program, so a bug or numerics


def finite_or_none(value: float) -> float | None:
    """SCIP reports infinity as +-1e20; JSON gets None instead."""
    return None if not math.isfinite(value) or abs(value) >= _INFINITY else float(value)


class IncumbentHistory(pyscipopt.Eventhdlr):
    """Records (time, primal bound, dual bound) at every new incumbent and every ``interval`` s of node solving."""

    _EVENTS = (pyscipopt.SCIP_EVENTTYPE.BESTSOLFOUND, pyscipopt.SCIP_EVENTTYPE.NODESOLVED)

    def __init__(self, interval: float):
        self.interval = interval
        self.rows: list[dict[str, Any]] = []
        self._last_sample = -math.inf

    def eventinit(self):
        for event in self._EVENTS:
            self.model.catchEvent(event, self)

    def eventexit(self):
        for event in self._EVENTS:
            self.model.dropEvent(event, self)

    def eventexec(self, event):
        model = self.model
        now = model.getSolvingTime()
        if event.getType() == pyscipopt.SCIP_EVENTTYPE.BESTSOLFOUND:
            # the primal bound is updated after this event; the new best solution already holds the value
            self.record(now, model.getSolObjVal(model.getBestSol()), model.getDualbound(), "incumbent")
        elif now - self._last_sample >= self.interval:
            self.record(now, model.getPrimalbound(), model.getDualbound(), "sample")

    def record(self, now: float, primal: float, dual: float, event: str) -> None:
        self.rows.append({"time_s": round(now, 4), "primal": finite_or_none(primal), "dual": finite_or_none(dual),
                          "event": event})
        self._last_sample = now
