"""A contact-only schedule made a foothold schedule: the stones of its stance runs, most preferred first
(:mod:`cheetah_jax.program.footholds`).

A stance run (foot, locations first..last) may stand on the regions :func:`allowed_regions` leaves it (all regions
if it leaves none, so the solve reports the run infeasible rather than no schedule existing). Among the product of
those choices, :func:`stone_choices` orders the schedules by

    key(choice) = ( - sum_runs  sum_{l in run} s~_{l, foot, r_run},    sum_runs  dist(x~_run, region r_run) ),

lexicographically: first the relaxation's region mass on the chosen stones (``relaxed_region`` s~, the region bits
of a relaxed solution, shape contact shape + (R,); none given: 0), then the distance from where
:func:`~cheetah_jax.program.initial_guess` puts the foot (x~, the mean of
:func:`~cheetah_jax.program.footholds.nominal_foot_x` over the run's knots: ``run_distances``) to the chosen
stones. Both terms are sums over runs, so the first choice takes, run by run, the stone the relaxation leans on
most, and where it leans on none the nearest one (:func:`with_nearest_regions`).
"""

from __future__ import annotations

import itertools

import numpy as np

from cheetah_jax.program.bounds import variable_bounds
from cheetah_jax.program.footholds import allowed_regions, run_distances, stance_runs
from cheetah_jax.program.problem import Problem


def stone_choices(problem: Problem, contact_schedule, relaxed_region=None, limit: int = 256,
                  bounds=None) -> list[np.ndarray]:
    """Every foothold schedule of ``contact_schedule`` over its runs' stones, in the order of the module
    docstring (ties in region order); the contact schedule alone off foothold terrain. There are prod_runs R_run
    of them (per-phase contacts on 4 phases: at most R^4); above ``limit`` (per-knot contacts, many runs) only the
    first, :func:`with_nearest_regions`. ``bounds``: the task's ``variable_bounds`` (computed when not given)."""
    contact = np.asarray(contact_schedule, float)
    if problem.n_regions == 0:
        return [contact.copy()]
    runs, options = run_options(problem, contact, relaxed_region, bounds)
    if np.prod([len(option) for option in options]) > limit:
        return [_first_choice(contact, runs, options)]
    ranked = sorted(itertools.product(*options), key=_preference)
    return [_schedule(contact, runs, [r for r, _, _ in choice]) for choice in ranked]


def with_nearest_regions(problem: Problem, contact_schedule, relaxed_region=None, bounds=None) -> np.ndarray:
    """The first of :func:`stone_choices`, run by run (the key is a sum over runs): without a relaxation, per
    stance run the allowed region nearest to the initial guess's foot there, so a run the bounds keep off the near
    stone (a landing beyond a gap, a step up) takes the far one."""
    contact = np.asarray(contact_schedule, float)
    if problem.n_regions == 0:
        return contact.copy()
    runs, options = run_options(problem, contact, relaxed_region, bounds)
    return _first_choice(contact, runs, options)


def run_options(problem: Problem, contact, relaxed_region=None, bounds=None) -> tuple[list, list[list[tuple]]]:
    """The stance runs of ``contact`` and, per run, ``(region, -relaxed mass, distance)`` of every region it may
    stand on (see the module docstring); ``bounds`` the task's ``variable_bounds`` (computed when not given)."""
    shape = contact.shape + (problem.n_regions,)
    if relaxed_region is not None and np.shape(relaxed_region) != shape:
        raise ValueError(f"relaxed_region has shape {np.shape(relaxed_region)}, expected {shape}")
    bounds = variable_bounds(problem) if bounds is None else bounds
    runs, options = stance_runs(contact), []
    for (foot, first, last), distance in zip(runs, run_distances(problem, contact, runs)):
        mass = (np.zeros(problem.n_regions) if relaxed_region is None
                else np.asarray(relaxed_region, float)[first:last + 1, foot].sum(axis=0))
        regions = allowed_regions(problem, foot, first, last, *bounds) or list(range(problem.n_regions))
        options.append([(r, -float(mass[r]), float(distance[r])) for r in regions])
    return runs, options


def _first_choice(contact: np.ndarray, runs: list, options: list[list[tuple]]) -> np.ndarray:
    """The first schedule in the module docstring's order, found run by run (its key is a sum over runs)."""
    return _schedule(contact, runs, [min(option, key=lambda item: item[1:])[0] for option in options])


def _preference(choice: tuple) -> tuple[float, float]:
    """The module docstring's key of one choice ``((region, -mass, distance) per run)``."""
    return sum(item[1] for item in choice), sum(item[2] for item in choice)


def _schedule(contact: np.ndarray, runs: list, regions: list[int]) -> np.ndarray:
    schedule = np.zeros(contact.shape)
    for (foot, first, last), r in zip(runs, regions):
        schedule[first:last + 1, foot] = 1 + r
    return schedule
