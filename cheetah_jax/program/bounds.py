"""Physical bounds on every decision variable, and bounds that pin a contact schedule.

These bound the search of the solvers (the exact solvers need finite bounds for branch-and-bound and big-M);
they restate the robot's limits and the task's extent, and are not part of what the verifier certifies:

* body x within [-e, travel + e] with e the largest leg extent; y between the terrain and the ballistic apex;
  theta within +-max_pitch of the terrain angle; |vx|, |vy| <= max_body_speed; |omega| <= max_pitch_rate;
* feet within e of the body's x range, between the terrain and the foot-height big-M; foot velocities within
  the foot speed big-M; force components within the force big-M, normal force component >= 0 on flat ground;
* contact in [0, 1]; phase durations in [d_min, d_max].

:func:`variable_bounds` intersects these with per-knot bounds that follow from the dynamics (reachable velocity
and position in the time elapsed and the time left, friction on the force, the rotated box on the feet), see
:func:`tighten_bounds`; every plan satisfying the constraints lies inside both.
"""

from __future__ import annotations

import numpy as np

from cheetah_jax.program import footholds
from cheetah_jax.program.problem import Problem, rest_state
from cheetah_jax.program.variables import Variables, contact_per_knot, variable_shapes


def variable_bounds(problem: Problem) -> tuple[Variables, Variables]:
    """The physical bounds, tightened per knot by what the dynamics imply (:func:`tighten_bounds`)."""
    return tighten_bounds(problem, *physical_bounds(problem))


def physical_bounds(problem: Problem) -> tuple[Variables, Variables]:
    """The robot's limits and the task's extent, the same at every knot."""
    shapes = variable_shapes(problem)
    reach = float(problem.max_leg_extent)
    travel = float(problem.travel)
    x_lo, x_hi = -reach, travel + reach
    foot_x_lo, foot_x_hi = (float(x) for x in problem.foot_x_range)
    ground_lo, ground_hi = (float(h) for h in problem.terrain.height_range(foot_x_lo, foot_x_hi))
    angle = problem.terrain.angle
    body_lo = np.array([x_lo, ground_lo, angle - problem.max_pitch, -problem.max_body_speed,
                        -problem.max_body_speed, -problem.max_pitch_rate])
    body_hi = np.array([x_hi, ground_hi + problem.max_body_height, angle + problem.max_pitch,
                        problem.max_body_speed, problem.max_body_speed, problem.max_pitch_rate])
    foot_lo = np.array([foot_x_lo, ground_lo])
    foot_hi = np.array([foot_x_hi, ground_hi + float(problem.big_m_height)])
    m_f, m_v = float(problem.big_m_force), float(problem.big_m_velocity)
    force_lo = np.array([-m_f, 0.0 if angle == 0.0 else -m_f])
    lower = Variables(
        body=np.broadcast_to(body_lo, shapes.body).copy(),
        foot_pos=np.broadcast_to(foot_lo, shapes.foot_pos).copy(),
        foot_vel=np.full(shapes.foot_vel, -m_v),
        force=np.broadcast_to(force_lo, shapes.force).copy(),
        contact=np.zeros(shapes.contact),
        durations=np.full(shapes.durations, problem.min_phase_duration),
        region=np.zeros(shapes.region),
    )
    upper = Variables(
        body=np.broadcast_to(body_hi, shapes.body).copy(),
        foot_pos=np.broadcast_to(foot_hi, shapes.foot_pos).copy(),
        foot_vel=np.full(shapes.foot_vel, m_v),
        force=np.full(shapes.force, m_f),
        contact=np.ones(shapes.contact),
        durations=np.full(shapes.durations, problem.max_phase_duration),
        region=np.ones(shapes.region),
    )
    return lower, upper


def with_fixed_contacts(lower: Variables, upper: Variables, schedule) -> tuple[Variables, Variables]:
    """Pin the contact bounds, and the foothold region bits, to a schedule of the contact variables' shape
    (0/1, or 0 / 1 + region on foothold terrain: :mod:`cheetah_jax.program.footholds`)."""
    schedule = np.asarray(schedule, dtype=float)
    if schedule.shape != lower.contact.shape:
        raise ValueError(f"schedule has shape {schedule.shape}, contact variables have {lower.contact.shape}")
    contact, region = footholds.split(schedule, lower.region.shape[-1])
    return (lower._replace(contact=contact, region=region.copy()),
            upper._replace(contact=contact.copy(), region=region.copy()))


def stance_foot_bounds(problem: Problem, lower: Variables, upper: Variables, schedule) -> tuple[Variables, Variables]:
    """Bounds implied by a schedule's rows with the contacts fixed: a stance foot's height on flat ground (the
    ``contact`` and ``terrain`` rows), and on foothold terrain its height and x interval on its region
    (``foothold`` too). Slopes have none (the height depends on P_x)."""
    lo, hi = (Variables(*(np.array(part, float) for part in side)) for side in (lower, upper))
    contact, region = footholds.split(schedule, problem.n_regions)
    stance = contact_per_knot(problem, contact) > 0.5
    if problem.n_regions:
        knot_region = contact_per_knot(problem, region)
        terrain = problem.terrain
        ground = knot_region @ terrain.heights
        lo.foot_pos[..., 0] = np.where(stance, np.maximum(lo.foot_pos[..., 0], knot_region @ terrain.starts),
                                       lo.foot_pos[..., 0])
        hi.foot_pos[..., 0] = np.where(stance, np.minimum(hi.foot_pos[..., 0], knot_region @ terrain.ends),
                                       hi.foot_pos[..., 0])
    elif not problem.terrain.sloped:
        ground = np.full(stance.shape, float(problem.terrain.height(0.0, np)))
        lo.foot_pos[..., 1] = np.maximum(lo.foot_pos[..., 1], ground)
    else:
        return lo, hi
    lo.foot_pos[..., 1] = np.where(stance, np.maximum(lo.foot_pos[..., 1], ground), lo.foot_pos[..., 1])
    hi.foot_pos[..., 1] = np.where(stance, np.minimum(hi.foot_pos[..., 1], ground), hi.foot_pos[..., 1])
    return lo, hi


# ------------------------------------------------------------------------------------------ tightening
def tighten_bounds(problem: Problem, lower: Variables, upper: Variables) -> tuple[Variables, Variables]:
    """Intersect ``lower``/``upper`` with bounds every plan obeys, per knot (see the module docstring's list).

    Each bound below follows from the dynamics rows and the other bounds, by induction along the grid:

    * durations: ``sum d = T`` gives ``d_p in [T - (P-1) d_max, T - (P-1) d_min]``; so the time ``t_k`` of
      knot k lies in ``[t_lo_k, t_hi_k]`` (extremes of a linear function over that box-and-simplex);
    * forces (flat ground): ``|F_x| <= mu F_y <= mu M_f`` (friction cone);
    * accelerations from the force bounds, ``|xdd| <= a_x``, ``ydd in [-g + sum F_y,lo / m, -g + sum F_y,hi / m]``,
      ``|thdd| <= alpha`` (largest moment arm of the boxes times the force bounds, over I);
    * rest-to-rest tasks (stand, translate): forward from knot 0, ``|vx_k| <= a_x t_k`` and, as Euler sums left
      Riemann sums of increasing functions, ``|x_k - x_0| <= a_x t_k^2 / 2``; backward from knot N,
      ``|vx_k| <= a_x (T - t_k)`` and ``|x_N - x_k| <= a_x ((T - t_k)^2 / 2 + h_max (T - t_k))``; the same for
      y (one-sided accelerations) and for omega and theta; periodic tasks: ``|x_k - x_0| <= v t_k`` and from the end;
    * feet: within the body's x/y range plus the extremes of the rotated kinematic box over the pitch range, per
      knot (at a rest pose, the level box itself: where each foot can stand at the start and the end).
    """
    lo = Variables(*(np.array(part, dtype=float) for part in lower))
    hi = Variables(*(np.array(part, dtype=float) for part in upper))
    d_lo, d_hi = _duration_bounds(problem, lo.durations, hi.durations)
    lo.durations[:], hi.durations[:] = d_lo, d_hi
    t_lo, t_hi = knot_time_bounds(problem, d_lo, d_hi)
    horizon, mass = problem.duration, problem.mass
    if problem.terrain.angle == 0.0:
        fx_max = problem.friction * hi.force[..., 1]
        hi.force[..., 0] = np.minimum(hi.force[..., 0], fx_max)
        lo.force[..., 0] = np.maximum(lo.force[..., 0], -fx_max)
    fx_abs = np.maximum(np.abs(lo.force[..., 0]), np.abs(hi.force[..., 0])).max(axis=0)
    a_x = fx_abs.sum() / mass
    a_down = problem.gravity - lo.force[..., 1].min(axis=0).sum() / mass
    a_up = hi.force[..., 1].max(axis=0).sum() / mass - problem.gravity
    rel_lo, rel_hi = _foot_offset_range(problem, lo.body[:, 2].min(), hi.body[:, 2].max())
    lever = np.maximum(np.abs(rel_lo), np.abs(rel_hi))  # (foot, xy) largest |P - r| component
    fy_abs = np.maximum(np.abs(lo.force[..., 1]), np.abs(hi.force[..., 1])).max(axis=0)
    alpha = float((lever[:, 0] * fy_abs + lever[:, 1] * fx_abs).sum() / problem.pitch_inertia)

    forward, backward = t_hi, horizon - t_lo
    h_max = d_hi.max() / problem.knots_per_phase
    tail = backward ** 2 / 2 + h_max * backward  # bound on sum_{j>=k} h_j (T - t_j)
    body_lo, body_hi = lo.body, hi.body
    if problem.task_kind in ("stand", "translate"):
        start = rest_state(problem, 0.0 * problem.travel, np)
        goal = rest_state(problem, problem.travel, np)
        _clip(body_lo, body_hi, 3, -a_x * np.minimum(forward, backward), a_x * np.minimum(forward, backward))
        _clip(body_lo, body_hi, 4, np.maximum(-a_down * forward, -a_up * backward),
              np.minimum(a_up * forward, a_down * backward))
        _clip(body_lo, body_hi, 5, -alpha * np.minimum(forward, backward), alpha * np.minimum(forward, backward))
        _clip(body_lo, body_hi, 0, np.maximum(start[0] - a_x * forward ** 2 / 2, goal[0] - a_x * tail),
              np.minimum(start[0] + a_x * forward ** 2 / 2, goal[0] + a_x * tail))
        _clip(body_lo, body_hi, 1, np.maximum(start[1] - a_down * forward ** 2 / 2, goal[1] - a_down * tail),
              np.minimum(start[1] + a_up * forward ** 2 / 2, goal[1] + a_up * tail))
        _clip(body_lo, body_hi, 2, np.maximum(start[2] - alpha * forward ** 2 / 2, goal[2] - alpha * tail),
              np.minimum(start[2] + alpha * forward ** 2 / 2, goal[2] + alpha * tail))
    else:
        speed = problem.max_body_speed
        travel = float(problem.travel)
        _clip(body_lo, body_hi, 0, np.maximum(-speed * forward, travel - speed * backward),
              np.minimum(speed * forward, travel + speed * backward))
    rel_lo, rel_hi = (np.stack(ends) for ends in zip(*(_foot_offset_range(problem, theta_lo, theta_hi)
                                                      for theta_lo, theta_hi in zip(body_lo[:, 2], body_hi[:, 2]))))
    for axis in (0, 1):  # per knot, over that knot's pitch range (the rest pose's at knots 0 and N)
        lo.foot_pos[..., axis] = np.maximum(lo.foot_pos[..., axis], body_lo[:, None, axis] + rel_lo[..., axis])
        hi.foot_pos[..., axis] = np.minimum(hi.foot_pos[..., axis], body_hi[:, None, axis] + rel_hi[..., axis])
    return lo, hi


def knot_time_bounds(problem: Problem, d_lo: np.ndarray, d_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smallest and largest time of every knot over durations in the box with ``sum d = T``."""
    n_phases, knots = problem.n_phases, problem.knots_per_phase
    t_lo, t_hi = np.empty(problem.n_knots), np.empty(problem.n_knots)
    for k in range(problem.n_knots):
        phase, offset = divmod(k, knots)
        weights = np.zeros(n_phases)
        weights[:min(phase, n_phases)] = 1.0
        if phase < n_phases:
            weights[phase] = offset / knots
        t_lo[k] = _linear_extreme(weights, d_lo, d_hi, problem.duration, minimize=True)
        t_hi[k] = _linear_extreme(weights, d_lo, d_hi, problem.duration, minimize=False)
    t_lo[[0, -1]] = t_hi[[0, -1]] = 0.0, problem.duration  # exact, free of rounding in the sums
    return t_lo, t_hi


def _duration_bounds(problem: Problem, d_lo: np.ndarray, d_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    total = problem.duration
    return (np.maximum(d_lo, total - (d_hi.sum() - d_hi)), np.minimum(d_hi, total - (d_lo.sum() - d_lo)))


def _linear_extreme(weights, d_lo, d_hi, total, minimize: bool) -> float:
    """min (or max) of weights . d over d_lo <= d <= d_hi, sum d = total: fill the cheapest (dearest) first."""
    d = d_lo.astype(float).copy()
    left = total - d.sum()
    for p in np.argsort(weights if minimize else -weights, kind="stable"):
        step = min(left, d_hi[p] - d[p])
        d[p] += step
        left -= step
    return float(weights @ d)


def _foot_offset_range(problem: Problem, theta_lo: float, theta_hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Extremes of P - r = R(theta) (center + u), u in the box, over theta in [theta_lo, theta_hi]: (foot, xy)."""
    ends = np.array([theta_lo, theta_hi])
    cos, sin = np.cos(ends), np.sin(ends)
    low, high = np.full((2, 2), np.inf), np.full((2, 2), -np.inf)
    for foot in range(2):
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                qx, qy = problem.foot_center[foot] + problem.box_half[foot] * np.array([sx, sy])
                xs, ys = cos * qx - sin * qy, sin * qx + cos * qy
                # sinusoids of theta: their extremes over the interval lie at its ends or at stationary points
                xs = np.concatenate([xs, _stationary_values(qx, -qy, theta_lo, theta_hi)])
                ys = np.concatenate([ys, _stationary_values(qy, qx, theta_lo, theta_hi)])
                low[foot] = np.minimum(low[foot], [xs.min(), ys.min()])
                high[foot] = np.maximum(high[foot], [xs.max(), ys.max()])
    return low, high


def _stationary_values(a: float, b: float, theta_lo: float, theta_hi: float) -> np.ndarray:
    """Values of a cos(theta) + b sin(theta) at its stationary points inside [theta_lo, theta_hi]."""
    base = np.arctan2(b, a)
    candidates = base + np.pi * np.arange(-3, 4)
    inside = candidates[(candidates >= theta_lo) & (candidates <= theta_hi)]
    return a * np.cos(inside) + b * np.sin(inside)


def _clip(lo: np.ndarray, hi: np.ndarray, column: int, new_lo, new_hi) -> None:
    lo[:, column] = np.maximum(lo[:, column], new_lo)
    hi[:, column] = np.minimum(hi[:, column], new_hi)
