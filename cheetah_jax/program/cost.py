"""The quadratic cost v^T Q v of the seed's section 1.2, assembled from named weights.

    J = sum_k w_k [ W_force sum_i |F_k^i|^2 / (m g)^2 + W_footvel sum_i |Pdot_k^i|^2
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
        "foot_velocity": problem.w_foot_velocity * (v.foot_vel ** 2).sum(axis=(1, 2)),
        "pitch": problem.w_pitch * pitch_error ** 2,
        "pitch_rate": problem.w_pitch_rate * v.body[:, 5] ** 2,
        "vertical_velocity": problem.w_vertical_velocity * v.body[:, 4] ** 2,
    }
    return {name: (w * value).sum() for name, value in integrands.items()}


def objective(problem: Problem, v: Variables, xp):
    return sum(cost_terms(problem, v, xp).values())
