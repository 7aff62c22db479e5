"""Plan -> Brax reference: generalized coordinates and velocities sampled at the env's dt.

A plan describes the body point r = (x, y) (the composite CoM at q = 0), the pitch theta (nose up
positive) and the ground contact points of the feet (front, hind) at N + 1 knots. Brax's
coordinates are qpos = (rootx, rootz, rooty, 6 joints) with

    torso origin o = r - R_ccw(theta) com_offset,   rootx = o_x,   rootz = o_y - torso_height,
    rooty = -theta,

and the joints follow from inverse kinematics (`kinematics.inverse_kinematics`) of the foot tips,
one capsule radius above the planned contact points, in the torso frame.

Resampling. Between knots the body pose and the feet are cubic Hermite interpolants of the plan's
positions and velocities (a stance foot with zero velocity at both ends stays exactly put); the
contact of a time is that of the interval containing it and the planned force is interpolated
linearly within stance and zero in swing. A periodic plan of duration D repeats: time t maps to
t mod D and cycle c = floor(t / D) shifts x (body and feet) by c * (x_N - x_0).
Velocities: root velocities are analytic (v_o = v_r - omega x R com_offset), joint velocities are
central differences of the IK solution over one env step.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cheetah_jax import kinematics as kin

PLAN_FOOT_OF_LEG = (1, 0)  # Brax legs (back, front) are the plan's feet (1 = hind, 0 = front)


@dataclasses.dataclass(frozen=True)
class PlanTrajectory:
    """The knot values of a plan that retargeting needs, in the plan's frame and foot order."""

    t: np.ndarray  # (N+1,) knot times, t[0] = 0
    body: np.ndarray  # (N+1, 6) x, y, theta, vx, vy, omega
    foot_pos: np.ndarray  # (N+1, 2, 2) [knot, foot (front, hind), xy] contact points
    foot_vel: np.ndarray  # (N+1, 2, 2)
    force: np.ndarray  # (N+1, 2, 2) ground reaction on the foot, N
    contact: np.ndarray  # (N+1, 2) 0/1 per knot; knot k's value holds on interval k
    com_offset: np.ndarray  # (2,) composite CoM minus torso origin, body frame
    periodic: bool

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    @property
    def cycle_shift(self) -> float:
        return float(self.body[-1, 0] - self.body[0, 0])

    def cycle_steps(self, dt: float) -> int:
        """Env steps in one cycle (1 for a plan that does not repeat): whole steps, a period within rounding of a
        whole number of them counting as that many (0.3 s // 0.05 s is 5.0 in floating point, not 6)."""
        return max(1, int(self.duration / dt + 1e-6)) if self.periodic else 1

    def period_steps(self, dt: float) -> int:
        """The period in env steps when the plan repeats with a whole number of them (its samples k and k + C
        are then the same pose), else 0 (not periodic at the env's step)."""
        steps = round(self.duration / dt)
        return steps if self.periodic and steps > 0 and abs(self.duration - steps * dt) < 1e-6 * dt else 0

    @property
    def mean_speed(self) -> float:
        return self.cycle_shift / self.duration


def trajectory_from_plan(plan) -> PlanTrajectory:
    """Knot arrays of a `cheetah_jax.plan.Plan` (which must hold a trajectory)."""
    from cheetah_jax.config import ConfigError
    from cheetah_jax.program import contact_per_knot
    from cheetah_jax.program.stance import foot_velocities

    if plan.variables is None:
        raise ConfigError(f"the plan has no trajectory (status {plan.status}): make a feasible plan first")
    v = plan.variables
    contact = contact_per_knot(plan.problem(), np.asarray(v.contact, dtype=float))
    return PlanTrajectory(
        t=np.asarray(plan.knot_times(), dtype=float),
        body=np.asarray(v.body, dtype=float),
        foot_pos=np.asarray(v.foot_pos, dtype=float),
        foot_vel=foot_velocities(plan.problem(), v),
        force=np.asarray(v.force, dtype=float),
        contact=np.round(np.asarray(contact, dtype=float)),
        com_offset=np.asarray(plan.config["robot"]["com_offset"], dtype=float),
        periodic=plan.config["task"]["kind"] == "periodic",
    )


@dataclasses.dataclass(frozen=True)
class Reference:
    """A Brax reference sampled at times k * dt, k = 0..T, legs in Brax order (back, front)."""

    dt: float
    qpos: np.ndarray  # (T+1, 9)
    qvel: np.ndarray  # (T+1, 9)
    contact: np.ndarray  # (T+1, 2) 0/1
    foot: np.ndarray  # (T+1, 2, 2) planned contact points, world (x, z)
    force: np.ndarray  # (T+1, 2, 2) planned ground reaction on each foot, world (x, z)
    body: np.ndarray  # (T+1, 3) planned x, y, theta of the body point r
    reachable: np.ndarray  # (T+1, 2) the IK found an exact solution within joint limits
    ik_error: np.ndarray  # (T+1, 2) tip distance from its target, m
    plan_speed: float


def _hermite(times, p, v, tau):
    """Cubic Hermite interpolant of positions p and velocities v (knots on axis 0) at tau."""
    k = np.clip(np.searchsorted(times, tau, side="right") - 1, 0, len(times) - 2)
    h = times[k + 1] - times[k]
    s = ((tau - times[k]) / np.where(h > 0, h, 1.0)).reshape((-1,) + (1,) * (p.ndim - 1))
    hh = h.reshape(s.shape)
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * p[k] + h10 * hh * v[k] + h01 * p[k + 1] + h11 * hh * v[k + 1]


def _sample(traj: PlanTrajectory, times: np.ndarray):
    """Body pose/velocity, feet, forces, contact at arbitrary times (periodic wrap when asked)."""
    if traj.periodic:
        cycles = np.floor(times / traj.duration)
        tau = times - cycles * traj.duration
    else:
        cycles = np.zeros_like(times)
        tau = np.clip(times, 0.0, traj.duration)
    shift = cycles * traj.cycle_shift
    pose = _hermite(traj.t, traj.body[:, :3], traj.body[:, 3:], tau)
    pose[:, 0] += shift
    rates = np.stack([np.interp(tau, traj.t, traj.body[:, j]) for j in range(3, 6)], axis=-1)
    feet = _hermite(traj.t, traj.foot_pos, traj.foot_vel, tau)
    feet[..., 0] += shift[:, None]
    k = np.clip(np.searchsorted(traj.t, tau, side="right") - 1, 0, len(traj.t) - 2)
    contact = traj.contact[k]
    force = np.stack(
        [np.stack([np.interp(tau, traj.t, traj.force[:, f, j]) for j in range(2)], -1) for f in range(2)], 1
    ) * contact[..., None]
    return pose, rates, feet, force, contact


def _root(pose, com_offset, model: kin.CheetahModel):
    """(x, z, pitch) of the torso origin for body-point poses (x, y, theta)."""
    pitch = -pose[:, 2]
    origin = pose[:, :2] - kin.rotate(pitch, np.broadcast_to(com_offset, pose[:, :2].shape))
    return np.stack([origin[:, 0], origin[:, 1], pitch], axis=-1)


def _plan_to_legs(a):
    """Reorder the plan's foot axis (axis 1) to Brax leg order."""
    return a[:, list(PLAN_FOOT_OF_LEG)]


def _joint_angles(root, feet_world, model: kin.CheetahModel):
    """IK of both legs: q (T, 6) in action order, reachable (T, 2), error (T, 2)."""
    tips = feet_world + np.array([0.0, model.foot_radius])
    qs, ok, err = [], [], []
    for i, leg in enumerate(model.legs):
        result = kin.inverse_kinematics(leg, kin.torso_from_world(root, tips[:, i]))
        qs.append(result.q)
        ok.append(result.reachable)
        err.append(result.error)
    return np.concatenate(qs, axis=-1), np.stack(ok, -1), np.stack(err, -1)


def _qpos(traj: PlanTrajectory, times: np.ndarray, model: kin.CheetahModel):
    pose, rates, feet, force, contact = _sample(traj, times)
    root = _root(pose, traj.com_offset, model)
    feet, force, contact = _plan_to_legs(feet), _plan_to_legs(force), _plan_to_legs(contact)
    joints, reachable, error = _joint_angles(root, feet, model)
    qpos = np.concatenate([root[:, :1], root[:, 1:2] - model.torso_height, root[:, 2:], joints], axis=-1)
    return qpos, pose, rates, feet, force, contact, reachable, error


def retarget(traj: PlanTrajectory, n_steps: int, dt: float, model: kin.CheetahModel | None = None,
             start_step: int = 0) -> Reference:
    """Sample the plan at (start_step + k) dt, k = 0..n_steps, as Brax coordinates (module docstring)."""
    model = model or kin.load_model()
    if not np.allclose(traj.com_offset, model.com_offset, atol=1e-3):
        raise ValueError(
            f"plan robot.com_offset {traj.com_offset} differs from the MJCF's composite CoM {model.com_offset}: "
            "make the plan with the Brax cheetah's robot values"
        )
    times = (start_step + np.arange(n_steps + 1)) * dt
    qpos, pose, rates, feet, force, contact, reachable, error = _qpos(traj, times, model)
    ahead, behind = (_qpos(traj, times + s * dt / 2, model)[0] for s in (1.0, -1.0))
    qvel = (ahead - behind) / dt
    pitch = -pose[:, 2]
    com_world = kin.rotate(pitch, np.broadcast_to(traj.com_offset, pose[:, :2].shape))
    omega = rates[:, 2]
    qvel[:, 0] = rates[:, 0] + omega * com_world[:, 1]  # v_o = v_r - omega x (R c): x += omega c_y
    qvel[:, 1] = rates[:, 1] - omega * com_world[:, 0]
    qvel[:, 2] = -omega
    return Reference(
        dt=dt,
        qpos=qpos,
        qvel=qvel,
        contact=contact,
        foot=feet,
        force=force,
        body=pose,
        reachable=reachable,
        ik_error=error,
        plan_speed=traj.mean_speed,
    )


def reference_from_states(qpos: np.ndarray, qvel: np.ndarray, dt: float, model: kin.CheetahModel) -> Reference:
    """The states a rollout visited (qpos, qvel (T+1, 9), one per env step) as a reference: a motion known to be
    physically achievable in the env, e.g. a trained RL policy's. It plans no contacts and no forces (both zero: a
    tracker may use neither); the body point and feet are those of the states, every sample is reachable, and its
    speed is the rollout's mean forward speed."""
    qpos, qvel = np.asarray(qpos, float), np.asarray(qvel, float)
    pitch = qpos[:, 2]
    root = np.stack([qpos[:, 0], qpos[:, 1] + model.torso_height, pitch], axis=-1)  # torso origin, world
    body_point = kin.world_from_torso(root, np.broadcast_to(model.com_offset, (len(qpos), 2)))
    feet = np.stack([kin.world_from_torso(root, kin.foot_tip(leg, qpos[:, list(leg.qpos_index)]))
                     - np.array([0.0, model.foot_radius]) for leg in model.legs], axis=1)
    samples = len(qpos)
    return Reference(
        dt=dt,
        qpos=qpos,
        qvel=qvel,
        contact=np.zeros((samples, 2)),
        foot=feet,
        force=np.zeros((samples, 2, 2)),
        body=np.concatenate([body_point, -pitch[:, None]], axis=-1),
        reachable=np.ones((samples, 2), bool),
        ik_error=np.zeros((samples, 2)),
        plan_speed=float((qpos[-1, 0] - qpos[0, 0]) / ((samples - 1) * dt)),
    )


def reach_report(ref: Reference) -> dict:
    """Where the IK targets were out of reach: counts and worst misses per leg."""
    report = {}
    for i, name in enumerate(kin.LEG_NAMES):
        bad = np.flatnonzero(~ref.reachable[:, i])
        report[name] = {
            "unreachable_samples": int(bad.size),
            "fraction": float(bad.size / ref.reachable.shape[0]),
            "max_error_m": float(ref.ik_error[:, i].max()),
            "first_times_s": [round(float(k * ref.dt), 3) for k in bad[:5]],
        }
    return report
