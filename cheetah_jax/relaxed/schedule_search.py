"""Which contact schedules to re-solve with fixed contacts, chosen by the relaxed solution.

The homotopy ends with contacts ``c_b`` per start ``b``, mostly near 0 or 1, and the multipliers of its rows.
The candidates are every start's rounding ``r_b = [c_b >= 1/2]``, then every schedule ``s`` within ``flips`` bit
flips of a rounding, ranked by the first-order change of the program's Lagrangian (cost plus rows priced by
their multipliers; the homotopy penalty left out) when the contacts move from ``c_b`` to ``s``,

    Delta(s) = min_b  g_b . (s - c_b),     g_b = d/dc (J + y^T h + lam^T g) at the start's point,

so a flip that the relaxation's prices say would pay comes before one they say would cost (the bits near 1/2
cost little to flip either way). The ``width`` first distinct schedules are solved as one batch of fixed-contact
NLPs (:mod:`cheetah_jax.relaxed.fixed_contact`) and the best certified plan wins.

**Cyclic shifts.** A periodic task with one contact pair per phase is invariant under rotating the phases (the
same gait, started at another phase: the periodic rows tie the last knot to the first, and the cost is a sum over
intervals), so a schedule and its rotations are one candidate: each is kept once, in the rotation met first.
"""

from __future__ import annotations

import itertools

import numpy as np

from cheetah_jax.program import Problem


def rotations_equivalent(problem: Problem) -> bool:
    """Whether rotating the phases of a schedule gives the same program (periodic, one contact pair per phase)."""
    return problem.task_kind == "periodic" and problem.contact_per == "phase"


def canonical(schedule: np.ndarray, rotations: bool) -> bytes:
    """A key equal for equivalent schedules: the smallest rotation's bytes, or the schedule's own."""
    s = np.asarray(schedule, np.int8)
    if not rotations:
        return s.tobytes()
    return min(np.roll(s, k, axis=0).tobytes() for k in range(len(s)))


def candidates(problem: Problem, relaxed_contacts: np.ndarray, gradient: np.ndarray, flips: int, width: int,
               exclude=frozenset()) -> np.ndarray:
    """Up to ``width`` distinct schedules (W, *contact_shape): every start's rounding, then the flips of at most
    ``flips`` bits of a rounding, cheapest predicted change first (see the module docstring); schedules whose
    :func:`canonical` key is in ``exclude`` (already solved) are left out. May be empty."""
    relaxed = np.asarray(relaxed_contacts, float).reshape((-1,) + problem.contact_shape)
    gradient = np.asarray(gradient, float).reshape(relaxed.shape)
    n_bits = relaxed[0].size
    rotations = rotations_equivalent(problem)
    scored: dict[bytes, tuple[float, np.ndarray]] = {}
    for c, g in zip(relaxed, gradient):
        rounded = (c >= 0.5).astype(float)
        for k in range(min(flips, n_bits) + 1):
            for bits in itertools.combinations(range(n_bits), k):
                schedule = rounded.copy().ravel()
                schedule[list(bits)] = 1.0 - schedule[list(bits)]
                schedule = schedule.reshape(problem.contact_shape)
                change = -np.inf if k == 0 else float(np.sum(g * (schedule - c)))
                key = canonical(schedule, rotations)
                if key in exclude:
                    continue
                if key not in scored or change < scored[key][0]:
                    scored[key] = (change, schedule)
    ranked = sorted(scored.items(), key=lambda item: (item[1][0], item[0]))
    return np.array([schedule for _, (_, schedule) in ranked[:width]]).reshape((-1,) + problem.contact_shape)
