"""A deterministic initial guess: the body glides from start to goal, feet sit on the ground under the boxes.

Durations are equal (T / P). The body moves at constant speed along the task's travel at the nominal height,
level with the terrain. Each foot in stance stays where it lands (the box centre under the body at the middle of
its phase, moved onto its region on foothold terrain), a swinging foot glides between those footholds a little
above the ground; stance feet share the body weight along the terrain normal. A schedule carries the region of
each stance on foothold terrain (:mod:`cheetah_jax.program.footholds`); without one, both feet stand throughout,
each on the region nearest to it.
"""

from __future__ import annotations

import numpy as np

from cheetah_jax.program import footholds
from cheetah_jax.program.footholds import body_x, nominal_foot_x
from cheetah_jax.program.nearest_stones import with_nearest_regions
from cheetah_jax.program.problem import Problem
from cheetah_jax.program.variables import Variables, contact_per_knot, variable_shapes

SWING_CLEARANCE = 0.05  # m above the terrain for a swinging foot (or the program's swing clearance, if higher)
REGION_MARGIN = 0.02  # m, how far inside its region's ends a stance foot is placed


def initial_guess(problem: Problem, schedule=None) -> Variables:
    n, phases = problem.n_knots, problem.n_phases
    durations = np.full(phases, problem.duration / phases)
    speed = float(problem.travel) / problem.duration
    x = body_x(problem)
    terrain, angle = problem.terrain, problem.terrain.angle
    body = np.zeros((n, 6))
    body[:, 0] = x
    body[:, 1] = terrain.height(x, np) + float(problem.nominal_height)
    body[:, 2] = angle
    body[:, 3] = speed
    body[:, 4] = speed * np.tan(angle)

    if schedule is None:
        schedule = with_nearest_regions(problem, np.ones(problem.contact_shape))
    contact_vars, region_vars = footholds.split(schedule, problem.n_regions)
    stance = contact_per_knot(problem, contact_vars) > 0.5
    foot_x = nominal_foot_x(problem, contact_vars)
    if problem.n_regions:
        knot_region = contact_per_knot(problem, region_vars)
        starts, ends = terrain.starts + REGION_MARGIN, terrain.ends - REGION_MARGIN
        inside = np.clip(foot_x, knot_region @ np.minimum(starts, ends), knot_region @ np.maximum(starts, ends))
        foot_x = np.where(stance, inside, foot_x)
    foot_y = terrain.height(foot_x, np) + np.where(stance, 0.0, max(SWING_CLEARANCE, problem.swing_clearance))
    foot_pos = np.stack([foot_x, foot_y], axis=-1)
    foot_vel = np.zeros_like(foot_pos)
    foot_vel[:-1] = np.diff(foot_pos, axis=0) / (problem.duration / problem.n_intervals)
    foot_vel = foot_vel[..., :variable_shapes(problem).foot_vel[-1]]  # none in the position form

    nx, ny = terrain.normal(foot_x, np)
    share = np.where(stance, 1.0, 0.0)
    share = share / np.maximum(share.sum(axis=1, keepdims=True), 1.0)
    weight = float(problem.body_weight) / max(ny.min(), 1e-6)
    force = np.stack([share * weight * nx, share * weight * ny], axis=-1)
    return Variables(body=body, foot_pos=foot_pos, foot_vel=foot_vel, force=force, contact=contact_vars,
                     durations=durations, region=region_vars)
