"""A contact-only schedule made a foothold schedule: each stance run on the region nearest to where the initial
guess puts the foot, among those the variable bounds let it stand on (:mod:`cheetah_jax.program.footholds`)."""

from __future__ import annotations

import numpy as np

from cheetah_jax.program.bounds import variable_bounds
from cheetah_jax.program.footholds import run_knots, allowed_regions, nominal_foot_x, stance_runs
from cheetah_jax.program.problem import Problem


def with_nearest_regions(problem: Problem, contact_schedule) -> np.ndarray:
    """A contact schedule with, per stance run, the region nearest to the initial guess's foot there among those
    the run may stand on (:func:`allowed_regions`; all regions if it may stand on none): so a run the bounds keep
    off the near stone (a landing beyond a gap, a step up) takes the far one."""
    contact = np.asarray(contact_schedule, float)
    if problem.n_regions == 0:
        return contact.copy()
    bounds = variable_bounds(problem)
    foot_x = nominal_foot_x(problem, contact)
    schedule = np.zeros(contact.shape)
    for foot, first, last in stance_runs(contact):
        candidates = allowed_regions(problem, foot, first, last, *bounds) or list(range(problem.n_regions))
        distance = problem.terrain.distance(foot_x[run_knots(problem, first, last), foot].mean())
        schedule[first:last + 1, foot] = 1 + min(candidates, key=lambda r: distance[r])
    return schedule
