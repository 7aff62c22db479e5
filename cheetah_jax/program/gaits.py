"""Textbook gaits over a task's phases, and contact schedules ordered by their distance to them.

The relaxed planner restarts its schedule search from :func:`structured_gaits`; the enumeration solves its
contact sequences in the order of :func:`likely_first`, so that on a task where few sequences are feasible
(stepping stones: each foot must leap once, and a foot the end pose keeps off every stone cannot stand last) the
gaits and their one-flip neighbours are solved before the rest.
"""

from __future__ import annotations

import numpy as np

from cheetah_jax.config.schedule import parse_sequence
from cheetah_jax.program.problem import Problem


def rests_at_both_ends(problem: Problem) -> bool:
    """Whether the good schedules stand on both feet first and last: a task from rest to rest (stand,
    translate) with at least 3 rows of contacts."""
    return problem.task_kind in ("stand", "translate") and problem.contact_shape[0] >= 3


def structured_gaits(problem: Problem) -> list[np.ndarray]:
    """A few textbook gaits over the task's phases, in this order (shown for 4 phases): standing ``DDDD``,
    pronking (both feet, with flights) ``D.D.`` and ``.D.D``, one jump ``D..D``, alternating feet ``FHFH`` and
    ``HFHF``, bounding ``F.H.`` and ``H.F.``. For a task from rest to rest every one stands on both feet in its
    first and last phase (:func:`rests_at_both_ends`); duplicates are dropped. None for contacts per knot."""
    if problem.contact_per != "phase":
        return []
    n = problem.n_phases

    def repeated(unit: str) -> str:
        return "".join(unit[k % len(unit)] for k in range(n))

    labels = [repeated("D"), repeated("D."), repeated(".D"), ("D" + "." * (n - 2) + "D")[:n], repeated("FH"),
              repeated("HF"), repeated("F.H."), repeated("H.F.")]
    if rests_at_both_ends(problem):
        labels = ["D" + label[1:-1] + "D" for label in labels]
    return [parse_sequence(label) for label in dict.fromkeys(labels)]


def likely_first(problem: Problem, schedules: list[np.ndarray]) -> list[np.ndarray]:
    """``schedules`` (contact schedules of the contact shape) sorted by the number of bits in which they differ
    from the nearest of :func:`structured_gaits`, then by that gait's place in its list; ties keep their order.
    Unchanged without gaits (contacts per knot)."""
    gaits = structured_gaits(problem)
    if not gaits:
        return list(schedules)

    def key(schedule) -> tuple[int, int]:
        distances = [int(np.sum(np.asarray(schedule) != gait)) for gait in gaits]
        return min(distances), int(np.argmin(distances))

    return sorted(schedules, key=key)
