"""The constraints of the planning problem, once, as named groups of residuals (aligator style).

Each :class:`ConstraintGroup` is a residual function plus a set: ``EQUALITY`` means r = 0, ``INEQUALITY``
means r <= 0. A residual has shape (L, F, C): L locations (knots, intervals indexed by their first knot,
phases, or one row for the task), F = 2 feet (front, hind) or 1, C rows. Rows are scaled to O(1): big-M rows
are divided by their M and friction rows by m g, so one tolerance fits every group.

Every group documents what it approximates. Contacts c and foothold region bits s enter linearly; they are binary
in the exact program and relaxed to [0, 1] by the relaxed planner; the verifier checks binary values separately.
Groups a formulation switches off (no foothold regions, no swing clearance) have no rows.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Callable, Literal

import numpy as np

from cheetah_jax.program.dynamics import body_rates
from cheetah_jax.program.initial_guess import initial_guess
from cheetah_jax.program.problem import Problem, rest_state
from cheetah_jax.program.variables import Variables, contact_per_knot, interval_steps


class Kind(enum.Enum):
    EQUALITY = "equality"  # r == 0
    INEQUALITY = "inequality"  # r <= 0


@dataclasses.dataclass(frozen=True)
class ConstraintGroup:
    name: str
    kind: Kind
    # where a row is: knot, phase (its first knot), phase (its middle knot), contact location (phase or knot), task
    per: Literal["knot", "phase", "middle", "contact", "task"]
    residual: Callable[[Problem, Variables, object], object]

    @property
    def doc(self) -> str:
        return (self.residual.__doc__ or "").strip()


def body_dynamics(problem: Problem, v: Variables, xp):
    """Transcribed body dynamics on every interval k (N, 1, 6).

    Euler (the seed's scheme): s_{k+1} - s_k - h_k s'_k = 0. Trapezoidal: s_{k+1} - s_k - h_k (s'_k + s'_{k+1}) / 2
    = 0, rotation included (the seed left its trapezoidal rotation dynamics out; the torque is evaluated at both
    knots like every other rate). Approximates the continuous dynamics with O(h) and O(h^2) local error.
    """
    rates = body_rates(problem, v, xp)
    h = interval_steps(problem, v.durations)[:, None]
    if problem.scheme == "euler":
        step = h * rates[:-1]
    else:
        step = 0.5 * h * (rates[:-1] + rates[1:])
    return (v.body[1:] - v.body[:-1] - step)[:, None, :]


def foot_dynamics(problem: Problem, v: Variables, xp):
    """Feet move with their velocity, Euler in both schemes: P_{k+1} - P_k - h_k Pdot_k = 0 (N, 2, 2).

    The seed keeps the feet Euler because trapezoidal quadrature cannot follow the discontinuous foot velocity at
    a contact switch. No rows in the position form (no Pdot: see ``stance_hold``).
    """
    if problem.stance == "position":
        return no_rows(problem.n_intervals, xp)
    h = interval_steps(problem, v.durations)[:, None, None]
    return v.foot_pos[1:] - v.foot_pos[:-1] - h * v.foot_vel[:-1]


def contact(problem: Problem, v: Variables, xp):
    """Big-M complementarity per knot and foot (N+1, 2, 9), the seed's section 1.3.2, scaled by each M.

    In stance (c = 1) the foot is on the terrain and does not move; in swing (c = 0) it carries no force:
    (P_y - h(P_x)) / M_h <= 1 - c;  +-Pdot_x / M_v <= 1 - c;  +-Pdot_y / M_v <= 1 - c;  +-F_x / M_f <= c;
    +-F_y / M_f <= c. M_f, M_v, M_h are the physical bounds of :class:`Problem`, so no plan within them is cut.
    The position form (``[program] stance = "position"``) has no Pdot rows (N+1, 2, 5): ``stance_hold`` keeps a
    stance foot still instead.
    """
    c = contact_per_knot(problem, v.contact)
    px, py = v.foot_pos[..., 0], v.foot_pos[..., 1]
    fx, fy = v.force[..., 0] / problem.big_m_force, v.force[..., 1] / problem.big_m_force
    swing = 1.0 - c
    gap = (py - problem.terrain.height(px, xp)) / problem.big_m_height
    if problem.stance == "position":
        return xp.stack([gap - swing, fx - c, -fx - c, fy - c, -fy - c], axis=-1)
    vx, vy = v.foot_vel[..., 0] / problem.big_m_velocity, v.foot_vel[..., 1] / problem.big_m_velocity
    return xp.stack([gap - swing, vx - swing, -vx - swing, vy - swing, -vy - swing,
                     fx - c, -fx - c, fy - c, -fy - c], axis=-1)


def stance_hold(problem: Problem, v: Variables, xp):
    """The position form of stance (the seed's to-do 2): no foot velocities; on every interval k (N, 2, 4)

        +-(P_{k+1} - P_k)_{x,y} / (M_v hbar) - (h_k / hbar) (1 - c_k) <= 0,

    with hbar = T / N: a foot in stance at knot k (c_k = 1) keeps its position to knot k+1 (so a stance phase holds
    the foot from its first knot to the first knot of the next phase, the seed's phase-boundary logic), and a
    swinging foot moves at most M_v per second. This is the velocity form with Pdot_k = (P_{k+1} - P_k) / h_k
    eliminated (its rows times h_k > 0), so both forms admit the same positions. A periodic task adds one
    location (N+1, 2, 4): the velocity form's Pdot_N = Pdot_0 with |Pdot_N| <= M_v (1 - c_N) says that a foot in
    stance at knot N holds still on interval 0, the same rows for k = 0 gated by c_N. No rows in the velocity form.
    """
    if problem.stance == "velocity":
        return no_rows(problem.n_intervals, xp)
    c = contact_per_knot(problem, v.contact)
    step = interval_steps(problem, v.durations)
    moves = (v.foot_pos[1:] - v.foot_pos[:-1]) / (problem.big_m_velocity * problem.nominal_step)
    allowance = (step[:, None] / problem.nominal_step) * (1.0 - c[:-1])
    if problem.task_kind == "periodic":
        moves = xp.concatenate([moves, moves[:1]])
        allowance = xp.concatenate([allowance, (1.0 - c[-1:]) * step[:1, None] / problem.nominal_step])
    allowance = allowance[..., None]
    return xp.concatenate([moves - allowance, -moves - allowance], axis=-1)


def terrain(problem: Problem, v: Variables, xp):
    """Feet never below the ground: h(P_x) - P_y <= 0 (N+1, 2, 1)."""
    px, py = v.foot_pos[..., 0], v.foot_pos[..., 1]
    return (problem.terrain.height(px, xp) - py)[..., None]


def foothold(problem: Problem, v: Variables, xp):
    """A foot with region bit s_r = 1 stands inside region r's interval [a_r, b_r] (N+1, 2, 2R), big-M:

        (a_r - P_x - M^a_r (1 - s_r)) / W <= 0,    (P_x - b_r - M^b_r (1 - s_r)) / W <= 0,

    with [x_lo, x_hi] the feet's x range (``Problem.foot_x_range``), W its width, M^a_r = max(a_r - x_lo, 0) and
    M^b_r = max(x_hi - b_r, 0): the smallest M that leaves every foot position free when s_r = 0. Standing inside
    the interval puts the foot at the region's height, since the ``contact`` and ``terrain`` rows hold a stance
    foot on the terrain surface, which is h_r there (:mod:`cheetah_jax.terrain`). No rows off foothold regions.
    """
    if problem.n_regions == 0:
        return no_rows(problem.n_knots, xp)
    s = contact_per_knot(problem, v.region)
    px = v.foot_pos[..., 0][..., None]
    x_lo, x_hi = problem.foot_x_range
    width = x_hi - x_lo
    starts, ends = problem.terrain.starts, problem.terrain.ends
    big_m_start = 0.5 * (starts - x_lo + xp.abs(starts - x_lo))
    big_m_end = 0.5 * (x_hi - ends + xp.abs(x_hi - ends))
    return xp.concatenate([(starts - px - big_m_start * (1.0 - s)) / width,
                           (px - ends - big_m_end * (1.0 - s)) / width], axis=-1)


def foothold_choice(problem: Problem, v: Variables, xp):
    """A stance foot chooses a region, a swinging foot none, per contact location and foot (L, 2, R + 1):

        c - sum_r s_r <= 0,    s_r - c <= 0.

    With binary bits a stance foot (c = 1) has some s_r = 1, and at most one, since the regions are disjoint and
    ``foothold`` puts the foot inside each chosen one. No rows off foothold regions.
    """
    if problem.n_regions == 0:
        return no_rows(problem.contact_shape[0], xp)
    c = v.contact[..., None]
    return xp.concatenate([c - v.region.sum(axis=-1, keepdims=True), v.region - c], axis=-1)


def swing_clearance(problem: Problem, v: Variables, xp):
    """Swing feet lift: at the middle knot m_p = p K + K // 2 of every phase p (P, 2, 1),

        s (1 - c_{m_p}) - (P_y - h(P_x))_{m_p} <= 0,

    with s = ``[program] swing_clearance``: a foot in swing there is at least s above the terrain under it (a foot
    in stance: the terrain row again). With s = 0 the group has no rows (the terrain row already says it). One row
    per phase asks the height only at its middle, not along the whole swing; a foot that swings through several
    phases lifts in each.
    """
    if problem.swing_clearance == 0.0:
        return no_rows(problem.n_phases, xp)
    middle = problem.middle_knots
    c = contact_per_knot(problem, v.contact)[middle]
    px, py = v.foot_pos[middle, :, 0], v.foot_pos[middle, :, 1]
    return (problem.swing_clearance * (1.0 - c) - (py - problem.terrain.height(px, xp)))[..., None]


def kinematics(problem: Problem, v: Variables, xp):
    """Kinematic box (N+1, 2, 4): -b_f/2 <= R(theta)^T (P_f - r) - P_center,f <= b_f/2 for each foot f (the seed's
    section 1.3.3, there with one size b for both feet).

    A box in the body frame inner-approximates the leg's reachable workspace; each foot's is sized inside the
    reach of its MJCF leg (:mod:`cheetah_jax.robot`).
    """
    x, y, theta = v.body[:, 0:1], v.body[:, 1:2], v.body[:, 2:3]
    cos, sin = xp.cos(theta), xp.sin(theta)
    dx, dy = v.foot_pos[..., 0] - x, v.foot_pos[..., 1] - y
    local_x = cos * dx + sin * dy - problem.foot_center[:, 0]
    local_y = -sin * dx + cos * dy - problem.foot_center[:, 1]
    half_w, half_h = problem.box_half[:, 0], problem.box_half[:, 1]
    return xp.stack([local_x - half_w, -local_x - half_w, local_y - half_h, -local_y - half_h], axis=-1)


def friction(problem: Problem, v: Variables, xp):
    """Coulomb friction cone about the terrain normal n(P_x) (N+1, 2, 3), scaled by m g (the seed's 1.3.4).

    f_n = F . n >= 0 and |F . t| <= mu f_n with t = (n_y, -n_x); exact in the plane (the 2-D cone is polyhedral).
    """
    nx, ny = problem.terrain.normal(v.foot_pos[..., 0], xp)
    fx, fy = v.force[..., 0] / problem.body_weight, v.force[..., 1] / problem.body_weight
    normal = fx * nx + fy * ny
    tangent = fx * ny - fy * nx
    return xp.stack([-normal, tangent - problem.friction * normal, -tangent - problem.friction * normal], axis=-1)


def boundary(problem: Problem, v: Variables, xp):
    """Initial and terminal conditions and the horizon T_end = T (1, 1, C) (the seed's section 1.3.5).

    ``stand`` and ``translate``: the body starts at rest at x = 0 and ends at rest at x = distance (0 for stand),
    level with the terrain at the nominal height. ``periodic``: x_0 = 0 and the terminal body state, feet, foot
    velocities (velocity form) and forces equal the initial ones shifted forward by speed x duration (and up the
    terrain), so the cycle repeats.
    """
    body, terrain_ = v.body, problem.terrain
    horizon = v.durations.sum() - problem.duration
    if problem.task_kind == "periodic":
        shift_x = problem.travel
        rise_body = terrain_.height(body[0, 0:1] + shift_x, xp) - terrain_.height(body[0, 0:1], xp)
        foot_x = v.foot_pos[0, :, 0]
        rise_feet = terrain_.height(foot_x + shift_x, xp) - terrain_.height(foot_x, xp)
        rows = [
            body[0, 0:1],
            body[-1, 0:1] - body[0, 0:1] - shift_x,
            body[-1, 1:2] - body[0, 1:2] - rise_body,
            body[-1, 2:] - body[0, 2:],
            v.foot_pos[-1, :, 0] - foot_x - shift_x,
            v.foot_pos[-1, :, 1] - v.foot_pos[0, :, 1] - rise_feet,
            (v.foot_vel[-1] - v.foot_vel[0]).reshape(-1),
            ((v.force[-1] - v.force[0]) / problem.body_weight).reshape(-1),
            xp.stack([horizon]),
        ]
    else:
        rows = [body[0] - rest_state(problem, 0.0 * problem.travel, xp),
                body[-1] - rest_state(problem, problem.travel, xp),
                xp.stack([horizon])]
    return xp.concatenate(rows)[None, None, :]


def no_rows(locations: int, xp):
    """An empty group (locations, 2, 0): a formulation choice that is switched off."""
    return xp.asarray(np.zeros((locations, 2, 0)))


def timing(problem: Problem, v: Variables, xp):
    """Switching times 0 <= Ts_1 <= ... <= T_end, as phase durations within [d_min, d_max] (P, 1, 2).

    With d_min >= 0 the ordering of the switching times Ts_i = d_1 + ... + d_i follows.
    """
    d = v.durations
    return xp.stack([problem.min_phase_duration - d, d - problem.max_phase_duration], axis=-1)[:, None, :]


CONSTRAINT_GROUPS: tuple[ConstraintGroup, ...] = (
    ConstraintGroup("body_dynamics", Kind.EQUALITY, "knot", body_dynamics),
    ConstraintGroup("foot_dynamics", Kind.EQUALITY, "knot", foot_dynamics),
    ConstraintGroup("contact", Kind.INEQUALITY, "knot", contact),
    ConstraintGroup("stance_hold", Kind.INEQUALITY, "knot", stance_hold),
    ConstraintGroup("terrain", Kind.INEQUALITY, "knot", terrain),
    ConstraintGroup("swing_clearance", Kind.INEQUALITY, "middle", swing_clearance),
    ConstraintGroup("foothold", Kind.INEQUALITY, "knot", foothold),
    ConstraintGroup("foothold_choice", Kind.INEQUALITY, "contact", foothold_choice),
    ConstraintGroup("kinematics", Kind.INEQUALITY, "knot", kinematics),
    ConstraintGroup("friction", Kind.INEQUALITY, "knot", friction),
    ConstraintGroup("boundary", Kind.EQUALITY, "task", boundary),
    ConstraintGroup("timing", Kind.INEQUALITY, "phase", timing),
)


def row_count(problem: Problem) -> int:
    """Rows of the program (equalities and inequalities, every group), as a solver receives them."""
    v = initial_guess(problem)
    return sum(int(np.size(group.residual(problem, v, np))) for group in CONSTRAINT_GROUPS)


def equality_residuals(problem: Problem, v: Variables, xp):
    """All equality rows, flattened and concatenated in group order."""
    return xp.concatenate([g.residual(problem, v, xp).reshape(-1) for g in CONSTRAINT_GROUPS
                           if g.kind is Kind.EQUALITY])


def inequality_residuals(problem: Problem, v: Variables, xp):
    """All inequality rows (<= 0), flattened and concatenated in group order."""
    return xp.concatenate([g.residual(problem, v, xp).reshape(-1) for g in CONSTRAINT_GROUPS
                           if g.kind is Kind.INEQUALITY])
