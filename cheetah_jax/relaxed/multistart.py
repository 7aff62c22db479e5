"""Deterministic initial guesses for the multi-start batch.

Start 0 is the program's :func:`~cheetah_jax.program.initial_guess` with every contact near 1/2 (no contact
decided; a seeded offset of at most ``SYMMETRY_BREAK`` moves it off 1/2, where the gradient of ``c (1 - c)``
vanishes and the homotopy would never push). Starts ``i > 0`` take distinct contact schedules drawn without replacement by
``numpy.random.default_rng(seed)``; for tasks that start and end at rest (stand, translate) the first and last
phases are double stance (every good plan of the standard translate task found by enumeration has them). Each
builds the initial guess for its schedule (footholds and forces consistent with it), softens its contacts to
``1/2 +- (1/2 - softness)`` so the homotopy may still change them, and perturbs every free variable by
``noise x`` its half bound range. The same seed gives the same starts on every machine. A start plan, when
given, replaces start 0 (its contacts softened the same way).
"""

from __future__ import annotations

import numpy as np

from cheetah_jax import program
from cheetah_jax.program import Layout, Problem
from cheetah_jax.program.gaits import rests_at_both_ends
from cheetah_jax.relaxed.first_order import transcription as tr

SOFTNESS = 0.2  # softened contacts are 0.2 and 0.8
SYMMETRY_BREAK = 0.05


def initial_guesses(problem: Problem, scale: tr.Scaling, box: tr.Box, starts: int, seed: int,
                    noise: float, start: program.Variables | None = None) -> np.ndarray:
    """(starts, n) scaled initial guesses inside the box."""
    layout = Layout(problem)
    lower, upper = np.asarray(box.lower), np.asarray(box.upper)
    center, half = np.asarray(scale.center), np.asarray(scale.half)
    schedules = distinct_schedules(problem, starts - 1, seed)
    rng = np.random.default_rng(seed)
    out = []
    for i in range(starts):
        if i == 0 and start is not None:
            guess = start._replace(contact=SOFTNESS + (1 - 2 * SOFTNESS) * np.asarray(start.contact, float))
            perturbation = np.zeros(layout.size)
        elif i == 0:
            guess = program.initial_guess(problem)
            offset = SYMMETRY_BREAK * rng.uniform(-1.0, 1.0, size=problem.contact_shape)
            guess = guess._replace(contact=0.5 + offset)
            perturbation = np.zeros(layout.size)
        else:
            schedule = schedules[(i - 1) % len(schedules)]
            guess = program.initial_guess(problem, schedule)
            guess = guess._replace(contact=SOFTNESS + (1 - 2 * SOFTNESS) * schedule)
            perturbation = noise * rng.standard_normal(layout.size)
        u = (np.asarray(layout.flatten(guess, np), float) - center) / half + perturbation
        out.append(np.clip(u, lower, upper))
    return np.stack(out)


def distinct_schedules(problem: Problem, count: int, seed: int) -> list[np.ndarray]:
    """Up to ``count`` distinct 0/1 schedules of the contact shape (fewer if fewer exist), seeded."""
    shape = problem.contact_shape
    free_rows = slice(1, shape[0] - 1) if rests_at_both_ends(problem) else slice(0, shape[0])
    free_bits = len(range(*free_rows.indices(shape[0]))) * shape[1]
    rng = np.random.default_rng(seed)
    if free_bits <= 20:
        codes = rng.permutation(2 ** free_bits)[:max(count, 1)]
        all_bits = [(int(code) >> np.arange(free_bits)) & 1 for code in codes]
    else:  # too many to enumerate: independent draws (duplicates are then unlikely)
        all_bits = list(rng.integers(0, 2, size=(max(count, 1), free_bits)))
    out = []
    for bits in all_bits:
        schedule = np.ones(shape)
        schedule[free_rows] = bits.reshape(-1, shape[1])
        out.append(schedule)
    return out
