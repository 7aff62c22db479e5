"""Which requirement most likely makes a task infeasible: reach, timing or the kinematic box.

Each check is a necessary condition for a plan, derived from the program's limits alone:

* timing: the phase durations must fit the horizon, ``P d_min <= T <= P d_max``;
* reach: from rest to rest with ``|vx| <= v`` and ``|ax| <= a`` (``a = 2 min(1, mu) M_f / m``, both feet pushing
  at the force bound inside the friction cone) the body covers at most ``v (T - v / a)`` when ``T >= 2 v / a``,
  else ``a T^2 / 4`` (bang-bang); a periodic task needs an average speed ``<= v``;
* box: at the rest pose each foot's kinematic box must reach the ground, or no foot can carry the body there.

A solver that ends infeasible calls :func:`infeasibility_message`, which names every failed check, or says that
none fails by itself (then it is their combination with the contact and force limits).
"""

from __future__ import annotations

import numpy as np

from cheetah_jax.program import Problem


def reach_limit(problem: Problem) -> float:
    """Farthest forward distance the body can cover in the task's time (m)."""
    v = problem.max_body_speed
    if problem.task_kind == "periodic":
        return v * problem.duration
    a = 2 * min(1.0, problem.friction) * problem.big_m_force / problem.mass
    t = problem.duration
    return v * (t - v / a) if t >= 2 * v / a else a * t * t / 4


def failed_checks(problem: Problem) -> list[str]:
    """One line per necessary condition the task violates (empty when none does)."""
    found = []
    p, t = problem.n_phases, problem.duration
    if not p * problem.min_phase_duration <= t <= p * problem.max_phase_duration:
        found.append(f"timing: {p} phases of {problem.min_phase_duration:g}..{problem.max_phase_duration:g} s "
                     f"cannot fill task.duration = {t:g} s (change grid.min/max_phase_duration or grid.phases)")
    needed, limit = abs(float(problem.travel)), reach_limit(problem)
    if needed > limit:
        found.append(f"reach: the task needs {needed:g} m in {t:g} s but with |vx| <= {problem.max_body_speed:g} "
                     f"m/s and the force bound the body covers at most {limit:.3g} m (shorten the distance or "
                     f"lengthen task.duration)")
    angle = problem.terrain.angle
    rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    for foot, name in enumerate(("front", "hind")):
        corners = [problem.foot_center[foot] + problem.box_half[foot] * np.array([sx, sy])
                   for sx in (-1, 1) for sy in (-1, 1)]
        lowest = min((rotation @ c)[1] for c in corners)
        if lowest > -float(problem.nominal_height):
            found.append(f"box: at the rest pose the {name} foot's kinematic box ends {lowest:+.3f} m below the "
                         f"CoM, above the ground at {-float(problem.nominal_height):+.3f} m (enlarge robot.box_size "
                         f"or robot.box_size_{name})")
    return found


def infeasibility_message(problem: Problem, local: bool = False) -> str:
    """The likely culprit in one line; ``local`` marks a verdict of a local solver (not a proof)."""
    found = failed_checks(problem)
    prefix = "reported infeasible by a local solver (not a proof)" if local else "proven infeasible"
    if found:
        return f"{prefix}; likely culprit: " + "; ".join(found)
    return (f"{prefix}; reach ({abs(float(problem.travel)):g} of at most {reach_limit(problem):.3g} m), timing and "
            "box each allow the task by themselves, so it is their combination with the contact, kinematic and "
            "force limits: try a longer task.duration, more grid.phases or knots, or a larger robot.box_size")
