"""Enumeration: every per-phase contact sequence, each solved as a continuous NLP by Ipopt.

With contact bits per phase there are ``4^P`` sequences ``s in {0,1}^(P x 2)``. For each, the contact entries
are pinned to ``s`` (``with_fixed_contacts``) and the remaining continuous program

    min_z f(z)   s.t.   g(z) in [lbg, ubg],  l(s) <= z <= u(s)

is solved by Ipopt from the deterministic guess ``initial_guess(problem, s)``; every plan Ipopt calls converged is
re-checked by the verifier. The best verified plan is exact over the discrete choices but only locally optimal
over the continuous ones (Ipopt is a local method on a nonconvex program), which ``info["guarantee"]`` says.
No sequence is skipped silently: every one has a row in ``info["table"]``, including those the time limit cut.
Sequences run in parallel processes, each process building the NLP and its Ipopt solver once.
"""

from __future__ import annotations

import concurrent.futures
import itertools
import multiprocessing
import os
import time
from typing import Any

import numpy as np

from cheetah_jax import program
from cheetah_jax.config import ConfigError
from cheetah_jax.status import Status

GUARANTEE = "exact over contact sequences; each fixed-contact NLP local (Ipopt)"

#: One letter per phase: both feet down, front only, hind only, flight.
_PHASE_LETTERS = {(1, 1): "D", (1, 0): "F", (0, 1): "H", (0, 0): "."}


def sequence_label(schedule: np.ndarray) -> str:
    """``[[1, 1], [0, 0], [1, 0]] -> "D.F"`` (rows are phases, columns the feet front, hind)."""
    return "".join(_PHASE_LETTERS[(int(f), int(h))] for f, h in np.asarray(schedule))


def all_schedules(n_phases: int) -> list[np.ndarray]:
    """The ``4^P`` contact schedules, each a ``(P, 2)`` 0/1 array, in a fixed order."""
    return [np.array(bits, dtype=float).reshape(n_phases, 2) for bits in itertools.product((1, 0), repeat=2 * n_phases)]


def check_enumerable(problem: program.Problem, max_sequences: int) -> int:
    """The number of sequences; a :class:`ConfigError` naming the fix when enumeration is not the tool."""
    if problem.contact_per != "phase":
        raise ConfigError(
            "solver 'enumerate' needs grid.contact_per = 'phase': with per-knot contact bits there are "
            f"4^{problem.n_knots} sequences; use solver scip or bonmin, or set grid.contact_per = 'phase'")
    count = 4 ** problem.n_phases
    if count > max_sequences:
        raise ConfigError(
            f"grid.phases = {problem.n_phases} gives {count} contact sequences, more than "
            f"solver.enumerate.max_sequences = {max_sequences}: lower grid.phases or raise the limit")
    return count
