"""Single-rigid-body dynamics with two point feet (the seed's section 1.3.1).

    m xdd = F_x^F + F_x^H,    m ydd = -m g + F_y^F + F_y^H,
    I thdd = sum_i (P^i - r) x F^i = sum_i (P_x^i - x) F_y^i - (P_y^i - y) F_x^i .

The state rate is s' = [vx, vy, omega, xdd, ydd, thdd]; the legs are massless, so the feet's motion enters only
through the moment arm of their forces.
"""

from __future__ import annotations

from cheetah_jax.program.problem import Problem
from cheetah_jax.program.variables import Variables


def torque(body, foot_pos, force):
    """Moment of both feet's forces about the CoM, per knot: sum_i (P^i - r) x F^i."""
    dx = foot_pos[:, :, 0] - body[:, 0:1]
    dy = foot_pos[:, :, 1] - body[:, 1:2]
    return (dx * force[:, :, 1] - dy * force[:, :, 0]).sum(axis=1)


def body_rates(problem: Problem, v: Variables, xp):
    """State rate s' at every knot, (N+1, 6)."""
    body, force = v.body, v.force
    return xp.stack([
        body[:, 3],
        body[:, 4],
        body[:, 5],
        force[:, :, 0].sum(axis=1) / problem.mass,
        force[:, :, 1].sum(axis=1) / problem.mass - problem.gravity,
        torque(body, v.foot_pos, force) / problem.pitch_inertia,
    ], axis=1)
