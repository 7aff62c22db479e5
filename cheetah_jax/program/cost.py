"""The quadratic cost v^T Q v of the seed's section 1.2, assembled from named weights.

    J = sum_k w_k [ W_force sum_i |F_k^i|^2 / (m g)^2 + W_footvel sum_i |Pdot_k^i|^2 (position form: see
                    foot_speed_squared)
                    + W_pitch (theta_k - a)^2 + W_rate omega_k^2 + W_vy vy_k^2 ]

with a the terrain angle and w_k the quadrature weights of the scheme on the *nominal* step hbar = T / N:
rectangle rule for Euler (w_k = hbar for k < N, w_N = 0), trapezoid rule for the trapezoidal scheme (hbar / 2 at
both ends). Using the nominal step keeps Q a fixed matrix (the cost stays a convex quadratic in the variables
even though the true steps h_k are decision variables). The price: a knot of a long phase costs the same as a knot
of a short one, so optimal plans tend to push durations to their limits and let the long phase carry the impulse
at low force (seen in SCIP's tiny-instance optimum, 0.5 s / 0.1 s). Weighting by the true h_k would make the cost
cubic; that choice is open.
"""

from __future__ import annotations

import numpy as np

from cheetah_jax.program.problem import Problem
from cheetah_jax.program.variables import Variables


def quadrature_weights(problem: Problem) -> np.ndarray:
    w = np.ones(problem.n_knots)
    if problem.scheme == "euler":
        w[-1] = 0.0
    else:
        w[0] = w[-1] = 0.5
    return w


def cost_terms(problem: Problem, v: Variables, xp) -> dict:
    """Each named term of J, already weighted and integrated."""
    w = quadrature_weights(problem) * problem.nominal_step
    pitch_error = v.body[:, 2] - problem.terrain.angle
    integrands = {
        "force": problem.w_force * (v.force ** 2).sum(axis=(1, 2)) / problem.body_weight ** 2,
        "foot_velocity": problem.w_foot_velocity * foot_speed_squared(problem, v, xp),
        "pitch": problem.w_pitch * pitch_error ** 2,
        "pitch_rate": problem.w_pitch_rate * v.body[:, 5] ** 2,
        "vertical_velocity": problem.w_vertical_velocity * v.body[:, 4] ** 2,
    }
    return {name: (w * value).sum() for name, value in integrands.items()}


def foot_speed_squared(problem: Problem, v: Variables, xp):
    """sum_i |Pdot_k^i|^2 per knot; in the position form its displacement equivalent sum_i |P_{k+1}^i - P_k^i|^2 /
    hbar^2 (on the nominal step, so the cost stays quadratic), at knot N that of interval 0 for a periodic task
    (the velocity form's Pdot_N = Pdot_0) and 0 otherwise (the velocity form's free Pdot_N is 0 at an optimum)."""
    if problem.stance == "velocity":
        return (v.foot_vel ** 2).sum(axis=(1, 2))
    moved = ((v.foot_pos[1:] - v.foot_pos[:-1]) ** 2).sum(axis=(1, 2)) / problem.nominal_step ** 2
    last = moved[:1] if problem.task_kind == "periodic" else 0.0 * moved[:1]
    return xp.concatenate([moved, last])


def objective(problem: Problem, v: Variables, xp):
    return sum(cost_terms(problem, v, xp).values())
