"""A deterministic initial guess: the body glides from start to goal, feet sit on the ground under the boxes.

Durations are equal (T / P). The body moves at constant speed along the task's travel at the nominal height,
level with the terrain. Each foot in stance stays where it lands (the box centre under the body at the middle of
its phase), a swinging foot glides between those footholds a little above the ground; stance feet share the body
weight along the terrain normal.
"""

from __future__ import annotations

import numpy as np

from cheetah_jax.program.problem import Problem
from cheetah_jax.program.variables import Variables, contact_per_knot

SWING_CLEARANCE = 0.05  # m above the terrain for a swinging foot


def initial_guess(problem: Problem, schedule=None) -> Variables:
    n, phases = problem.n_knots, problem.n_phases
    durations = np.full(phases, problem.duration / phases)
    t = np.linspace(0.0, problem.duration, n)
    travel = float(problem.travel)
    speed = travel / problem.duration
    x = speed * t
    terrain, angle = problem.terrain, problem.terrain.angle
    body = np.zeros((n, 6))
    body[:, 0] = x
    body[:, 1] = terrain.height(x, np) + float(problem.nominal_height)
    body[:, 2] = angle
    body[:, 3] = speed
    body[:, 4] = speed * np.tan(angle)

    contact_vars = np.ones(problem.contact_shape) if schedule is None else np.asarray(schedule, float)
    stance = contact_per_knot(problem, contact_vars) > 0.5
    center_x = np.cos(angle) * problem.foot_center[:, 0] - np.sin(angle) * problem.foot_center[:, 1]
    phase = problem.phase_of_knot
    mid_x = speed * (np.arange(phases) + 0.5) * problem.duration / phases
    foot_x = np.empty((n, 2))
    for foot in range(2):
        hold = mid_x[phase] + center_x[foot]
        glide = x + center_x[foot]
        foot_x[:, foot] = np.where(stance[:, foot], hold, glide)
    foot_y = terrain.height(foot_x, np) + np.where(stance, 0.0, SWING_CLEARANCE)
    foot_pos = np.stack([foot_x, foot_y], axis=-1)
    foot_vel = np.zeros_like(foot_pos)
    foot_vel[:-1] = np.diff(foot_pos, axis=0) / (problem.duration / problem.n_intervals)

    nx, ny = terrain.normal(foot_x, np)
    share = np.where(stance, 1.0, 0.0)
    share = share / np.maximum(share.sum(axis=1, keepdims=True), 1.0)
    weight = float(problem.body_weight) / max(ny.min(), 1e-6)
    force = np.stack([share * weight * nx, share * weight * ny], axis=-1)
    return Variables(body=body, foot_pos=foot_pos, foot_vel=foot_vel, force=force, contact=contact_vars,
                     durations=durations)
