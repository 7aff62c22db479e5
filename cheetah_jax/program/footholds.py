"""Foothold schedules: the contact bits and the region each stance stands on, as one integer array.

On a terrain of foothold regions (:class:`~cheetah_jax.terrain.Regions`, R regions) every contact location
(phase, or knot) and foot has region bits ``s_r`` beside its contact bit ``c`` (``Variables.region``); the rows of
:mod:`cheetah_jax.program.constraints` (``foothold``, ``foothold_choice``) make a stance foot stand on exactly one
region and a swinging one on none. Wherever a solver fixes the discrete choices (the enumeration, a fixed
schedule, the relaxed planner's fixed-contact solves) it takes a *schedule* of the contact shape holding

    0 (swing)   or   1 + r (stance on region r),

so the region choice is part of the schedule and every fixed-contact path pins it like the contacts
(:func:`split`). Off foothold regions (R = 0) a schedule is the 0/1 contact schedule itself.

**Region choices of a contact schedule** (:func:`region_choices`, what the enumeration solves). A stance foot holds
its position from knot to knot, so a *run* of consecutive stance locations of one foot stands at one point, on one
region (regions are disjoint). A run may take region r only if r's interval meets the foot's x bounds and r's
height lies within its y bounds at every knot of the run (:func:`~cheetah_jax.program.variable_bounds`, which
every plan obeys: at the rest poses of the start and the end, the level kinematic box); the choices are the
product over runs, nearest stones first (:func:`run_distances`). Both prunings are exact: no feasible plan is
left out.

A contact-only schedule (from letters, or a rounding of relaxed contacts) gets, run by run, the region nearest to
where :func:`~cheetah_jax.program.initial_guess` puts the foot among those the run may take
(:func:`cheetah_jax.program.nearest_stones.with_nearest_regions`): a deterministic choice, not a search.
"""

from __future__ import annotations

import itertools

import numpy as np

from cheetah_jax.program.problem import Problem
from cheetah_jax.program.variables import contact_per_knot


def split(schedule, n_regions: int) -> tuple[np.ndarray, np.ndarray]:
    """Contact bits (contact shape) and region bits (contact shape + (R,)) of a schedule, R = ``n_regions``."""
    schedule = np.rint(np.asarray(schedule, float)).astype(int)
    contact = (schedule > 0).astype(float)
    region = (schedule[..., None] == 1 + np.arange(n_regions)).astype(float)
    return contact, region


def join(contact, region) -> np.ndarray:
    """The schedule of binary contact and region bits (the inverse of :func:`split`)."""
    contact, region = np.asarray(contact, float), np.asarray(region, float)
    chosen = 1 + np.argmax(region, axis=-1) if region.shape[-1] else np.ones(contact.shape, int)
    return np.where(contact > 0.5, chosen, 0).astype(float)


def label(problem: Problem, schedule) -> str:
    """``D.F.`` letters, and on foothold regions each stance's region per foot: ``D.F. 0-1-/0---``."""
    from cheetah_jax.config.schedule import sequence_label

    contact, _ = split(schedule, problem.n_regions)
    letters = sequence_label(contact) if problem.contact_per == "phase" else "".join(
        str(int(c)) for c in contact.ravel())
    if problem.n_regions == 0:
        return letters
    schedule = np.rint(np.asarray(schedule, float)).astype(int)
    per_foot = ["".join("-" if s == 0 else str(s - 1) for s in schedule[:, foot]) for foot in range(2)]
    return f"{letters} {'/'.join(per_foot)}"


def stance_runs(contact) -> list[tuple[int, int, int]]:
    """Maximal runs of stance locations ``(foot, first, last)`` (inclusive), per foot in order."""
    runs = []
    for foot in range(contact.shape[1]):
        location = 0
        while location < contact.shape[0]:
            if contact[location, foot] > 0.5:
                last = location
                while last + 1 < contact.shape[0] and contact[last + 1, foot] > 0.5:
                    last += 1
                runs.append((foot, location, last))
                location = last + 1
            else:
                location += 1
    return runs


def run_knots(problem: Problem, first: int, last: int) -> np.ndarray:
    """Knots of locations first..last and the knot after them: where a stance foot of that run stands still."""
    size = 1 if problem.contact_per == "knot" else problem.knots_per_phase
    return np.arange(first * size, min((last + 1) * size, problem.n_knots - 1) + 1)


def region_choices(problem: Problem, contact_schedule, lower, upper) -> list[np.ndarray]:
    """Every schedule of ``contact_schedule`` with a region per stance run (see the module docstring), nearest
    stones first (the summed :func:`run_distances` of its runs; ties in region order: the order of
    :func:`~cheetah_jax.program.nearest_stones.stone_choices` without a relaxation); for R = 0 the contact schedule
    alone."""
    contact = np.asarray(contact_schedule, float)
    if problem.n_regions == 0:
        return [contact.copy()]
    runs = stance_runs(contact)
    options = [allowed_regions(problem, foot, first, last, lower, upper) for foot, first, last in runs]
    distances = run_distances(problem, contact, runs)
    nearest = sorted(itertools.product(*options), key=lambda choice: sum(d[r] for d, r in zip(distances, choice)))
    schedules = []
    for choice in nearest:
        schedule = np.zeros(contact.shape)
        for (foot, first, last), r in zip(runs, choice):
            schedule[first:last + 1, foot] = 1 + r
        schedules.append(schedule)
    return schedules


def run_distances(problem: Problem, contact, runs) -> list[np.ndarray]:
    """Per stance run ``(foot, first, last)``, the distance (R,) from where :func:`nominal_foot_x` puts the foot
    (its mean over the run's knots) to every region."""
    foot_x = nominal_foot_x(problem, contact)
    return [problem.terrain.distance(foot_x[run_knots(problem, first, last), foot].mean())
            for foot, first, last in runs]


def allowed_regions(problem: Problem, foot: int, first: int, last: int, lower, upper) -> list[int]:
    """The regions a stance run (foot, locations first..last) may stand on: its interval meets the foot's x bounds
    and its height lies within the foot's y bounds at every knot of the run (see the module docstring)."""
    knots = run_knots(problem, first, last)
    x_lo, y_lo = lower.foot_pos[knots, foot].max(axis=0)
    x_hi, y_hi = upper.foot_pos[knots, foot].min(axis=0)
    terrain = problem.terrain
    return [r for r in range(problem.n_regions) if terrain.starts[r] <= x_hi and terrain.ends[r] >= x_lo
            and y_lo <= terrain.heights[r] <= y_hi]


def body_x(problem: Problem) -> np.ndarray:
    """The nominal body x at every knot (N+1,): constant speed along the task's travel."""
    return float(problem.travel) / problem.duration * np.linspace(0.0, problem.duration, problem.n_knots)


def nominal_foot_x(problem: Problem, contact) -> np.ndarray:
    """Foot x at every knot (N+1, 2): a stance foot at the box centre under the body at the middle of its phase,
    a swinging foot at the box centre under the body."""
    x = body_x(problem)
    angle, phases = problem.terrain.angle, problem.n_phases
    stance = contact_per_knot(problem, np.asarray(contact, float)) > 0.5
    center_x = np.cos(angle) * problem.foot_center[:, 0] - np.sin(angle) * problem.foot_center[:, 1]
    mid_x = float(problem.travel) / problem.duration * (np.arange(phases) + 0.5) * problem.duration / phases
    hold = mid_x[problem.phase_of_knot][:, None] + center_x
    return np.where(stance, hold, x[:, None] + center_x)
