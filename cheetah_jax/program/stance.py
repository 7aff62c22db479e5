"""The two stance forms (``[program] stance``) admit the same plans: a plan of one, in the other's variables.

The velocity form has foot velocities ``Pdot`` with ``P_{k+1} - P_k = h_k Pdot_k`` and holds a stance foot by
``|Pdot_k| <= M_v (1 - c_k)``; the position form has no ``Pdot`` and holds it by ``|P_{k+1} - P_k| <= h_k M_v
(1 - c_k)`` (:func:`cheetah_jax.program.constraints.stance_hold`). So a plan converts both ways:

* velocity -> position: drop ``Pdot``;
* position -> velocity: ``Pdot_k = (P_{k+1} - P_k) / h_k`` for k < N, and ``Pdot_N = Pdot_0`` for a periodic task
  (its boundary rows), else 0 (a stance foot at knot N needs it; nothing else reads it).

Only the foot-velocity cost differs: the position form prices displacements on the nominal step
(:func:`cheetah_jax.program.cost.foot_speed_squared`).
"""

from __future__ import annotations

import numpy as np

from cheetah_jax.program.problem import Problem
from cheetah_jax.program.variables import Variables, interval_steps


def foot_velocities(problem: Problem, v: Variables) -> np.ndarray:
    """The plan's foot velocities (N+1, 2, 2): its own, or those its positions imply (see the module docstring)."""
    if np.shape(v.foot_vel)[-1] == 2:
        return np.asarray(v.foot_vel, float)
    foot_pos = np.asarray(v.foot_pos, float)
    velocity = np.zeros(foot_pos.shape)
    velocity[:-1] = np.diff(foot_pos, axis=0) / interval_steps(problem, np.asarray(v.durations, float))[:, None, None]
    if problem.task_kind == "periodic":
        velocity[-1] = velocity[0]
    return velocity


def in_stance_form(problem: Problem, v: Variables) -> Variables:
    """``v`` (of either form) in the variables of ``problem``'s stance form."""
    velocity = foot_velocities(problem, v)
    return v._replace(foot_vel=velocity if problem.stance == "velocity" else velocity[..., :0])
