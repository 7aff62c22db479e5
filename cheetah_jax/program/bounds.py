"""Physical bounds on every decision variable, and bounds that pin a contact schedule.

These bound the search of the solvers (the exact solvers need finite bounds for branch-and-bound and big-M);
they restate the robot's limits and the task's extent, and are not part of what the verifier certifies:

* body x within [-e, travel + e] with e the largest leg extent; y between the terrain and the ballistic apex;
  theta within +-max_pitch of the terrain angle; |vx|, |vy| <= max_body_speed; |omega| <= max_pitch_rate;
* feet within e of the body's x range, between the terrain and the foot-height big-M; foot velocities within
  the foot speed big-M; force components within the force big-M, normal force component >= 0 on flat ground;
* contact in [0, 1]; phase durations in [d_min, d_max].
"""

from __future__ import annotations

import numpy as np

from cheetah_jax.program.problem import Problem
from cheetah_jax.program.variables import Variables, variable_shapes


def variable_bounds(problem: Problem) -> tuple[Variables, Variables]:
    shapes = variable_shapes(problem)
    reach = float(problem.max_leg_extent)
    travel = float(problem.travel)
    x_lo, x_hi = -reach, travel + reach
    heights = [problem.terrain.height(x, np) for x in (x_lo - reach, x_hi + reach)]
    ground_lo, ground_hi = float(min(heights)), float(max(heights))
    angle = problem.terrain.angle
    body_lo = np.array([x_lo, ground_lo, angle - problem.max_pitch, -problem.max_body_speed,
                        -problem.max_body_speed, -problem.max_pitch_rate])
    body_hi = np.array([x_hi, ground_hi + problem.max_body_height, angle + problem.max_pitch,
                        problem.max_body_speed, problem.max_body_speed, problem.max_pitch_rate])
    foot_lo = np.array([x_lo - reach, ground_lo])
    foot_hi = np.array([x_hi + reach, ground_hi + float(problem.big_m_height)])
    m_f, m_v = float(problem.big_m_force), float(problem.big_m_velocity)
    force_lo = np.array([-m_f, 0.0 if angle == 0.0 else -m_f])
    lower = Variables(
        body=np.broadcast_to(body_lo, shapes.body).copy(),
        foot_pos=np.broadcast_to(foot_lo, shapes.foot_pos).copy(),
        foot_vel=np.full(shapes.foot_vel, -m_v),
        force=np.broadcast_to(force_lo, shapes.force).copy(),
        contact=np.zeros(shapes.contact),
        durations=np.full(shapes.durations, problem.min_phase_duration),
    )
    upper = Variables(
        body=np.broadcast_to(body_hi, shapes.body).copy(),
        foot_pos=np.broadcast_to(foot_hi, shapes.foot_pos).copy(),
        foot_vel=np.full(shapes.foot_vel, m_v),
        force=np.full(shapes.force, m_f),
        contact=np.ones(shapes.contact),
        durations=np.full(shapes.durations, problem.max_phase_duration),
    )
    return lower, upper


def with_fixed_contacts(lower: Variables, upper: Variables, schedule) -> tuple[Variables, Variables]:
    """Pin the contact bounds to a 0/1 schedule of the contact variables' shape."""
    schedule = np.asarray(schedule, dtype=float)
    if schedule.shape != lower.contact.shape:
        raise ValueError(f"schedule has shape {schedule.shape}, contact variables have {lower.contact.shape}")
    return lower._replace(contact=schedule.copy()), upper._replace(contact=schedule.copy())
