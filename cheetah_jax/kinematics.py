"""Planar kinematics of the Brax half-cheetah, derived from its MJCF with MuJoCo.

The model moves in MuJoCo's x-z plane and every hinge turns about +y. A rotation by `phi` about +y
maps a vector (x, z) to

    R(phi) (x, z) = (x cos(phi) + z sin(phi), -x sin(phi) + z cos(phi)),

so a positive angle turns +x toward -z (nose down for the torso). Each leg is a chain
hip -a-> knee -b-> ankle -c-> foot tip, with joint angles q1 (thigh), q2 (shin), q3 (foot):

    tip(q) = hip + R(q1) a + R(q1 + q2) b + R(q1 + q2 + q3) c          (torso frame)

where `a`, `b` are the child-body offsets and `c` the lower end of the foot capsule's axis; the
ground contact lies one capsule radius below the tip. The derivative of a point p of the chain by
joint j is S (p - o_j) with S (x, z) = (z, -x) and o_j the joint's position.

Inverse kinematics. Three joints for a 2-D target leave one degree of freedom. Fixing the foot
angle q3 makes shin + foot one rigid link d(q3) = b + R(q3) c, and the law of cosines gives q2
(two knee branches) and then q1 in closed form. Among the exact solutions on a grid of q3 inside
its limits, both branches, we keep the one within all joint limits of least spring energy
sum_j k_j q_j^2 (the joints' passive springs pull toward q = 0, so this is the posture the motors
hold most cheaply). When no solution is within the limits the target is out of reach: we return
the limit-clipped candidate whose tip is closest to the target and flag it.
"""

from __future__ import annotations

import dataclasses
import functools

import mujoco
import numpy as np

from cheetah_jax.mjcf import brax_half_cheetah_xml, mjcf_geometry

LEG_NAMES = ("back", "front")  # Brax/MJCF order of the legs (actions and qpos[3:9])
LEG_BODIES = {"back": ("bthigh", "bshin", "bfoot"), "front": ("fthigh", "fshin", "ffoot")}
TORSO_BODY = "torso"
N_ROOT = 3  # rootx, rootz, rooty lead qpos


def rotate(phi, v, xp=np):
    """R(phi) applied to v (..., 2) = (x, z); phi broadcasts against v[..., 0]."""
    c, s = xp.cos(phi), xp.sin(phi)
    return xp.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], axis=-1)


def planar_angle(v, xp=np):
    """Polar angle of v (..., 2) measured from +x toward +z; R(phi) subtracts phi from it."""
    return xp.arctan2(v[..., 1], v[..., 0])


@dataclasses.dataclass(frozen=True)
class Leg:
    """One 3-link leg in the torso frame (x, z); arrays are numpy."""

    name: str
    hip: np.ndarray  # (2,) thigh joint position
    offsets: np.ndarray  # (3, 2) a (hip->knee), b (knee->ankle), c (ankle->foot tip), at q = 0
    lower: np.ndarray  # (3,) joint limits
    upper: np.ndarray
    stiffness: np.ndarray  # (3,) passive spring N m/rad
    qpos_index: tuple[int, int, int]


@dataclasses.dataclass(frozen=True)
class CheetahModel:
    """Geometry and joint springs of the half-cheetah, read from the MJCF."""

    legs: tuple[Leg, Leg]  # in LEG_NAMES order
    torso_height: float  # z of the torso body at qpos = 0
    foot_radius: float  # capsule radius: contact point lies this far below the foot tip
    com_offset: np.ndarray  # (2,) composite centre of mass at q = 0 minus torso origin (x, z)
    total_mass: float
    stiffness: np.ndarray  # (6,) joint springs, action order
    damping: np.ndarray  # (6,) joint damping, action order

    def leg(self, name: str) -> Leg:
        return self.legs[LEG_NAMES.index(name)]


@functools.cache
def load_model(xml_path: str | None = None) -> CheetahModel:
    """Read the leg chains, limits and springs from the MJCF (CoM and mass: `cheetah_jax.robot`)."""
    m = mujoco.MjModel.from_xml_path(str(xml_path or brax_half_cheetah_xml()))
    geometry = mjcf_geometry(xml_path)

    def body(name):
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)

    def xz(v):
        return np.array([v[0], v[2]], dtype=float)

    torso = body(TORSO_BODY)
    legs, radius = [], None
    for name in LEG_NAMES:
        ids = [body(b) for b in LEG_BODIES[name]]
        joints = [int(m.body_jntadr[i]) for i in ids]
        if any(np.any(m.jnt_pos[j] != 0) for j in joints):
            raise ValueError("kinematics assumes each leg joint sits at its body's origin")
        foot_geom = int(m.body_geomadr[ids[2]])
        rmat = np.zeros(9)
        mujoco.mju_quat2Mat(rmat, m.geom_quat[foot_geom])
        axis = rmat.reshape(3, 3)[:, 2] * m.geom_size[foot_geom][1]
        ends = [m.geom_pos[foot_geom] + axis, m.geom_pos[foot_geom] - axis]
        tip = min(ends, key=lambda e: e[2])  # lower end of the capsule at q = 0
        radius = float(m.geom_size[foot_geom][0])
        legs.append(
            Leg(
                name=name,
                hip=xz(m.body_pos[ids[0]]),
                offsets=np.stack([xz(m.body_pos[ids[1]]), xz(m.body_pos[ids[2]]), xz(tip)]),
                lower=m.jnt_range[joints, 0].copy(),
                upper=m.jnt_range[joints, 1].copy(),
                stiffness=m.jnt_stiffness[joints].copy(),
                qpos_index=tuple(int(m.jnt_qposadr[j]) for j in joints),
            )
        )
    act_joints = m.actuator_trnid[:, 0]
    return CheetahModel(
        legs=tuple(legs),
        torso_height=float(m.body_pos[torso][2]),
        foot_radius=radius,
        com_offset=np.asarray(geometry.com_offset),
        total_mass=geometry.mass,
        stiffness=m.jnt_stiffness[act_joints].copy(),
        damping=m.dof_damping[m.jnt_dofadr[act_joints]].copy(),
    )


def leg_points(leg: Leg, q, xp=np):
    """Joint positions and tip of `leg` for angles q (..., 3): (..., 4, 2) [hip, knee, ankle, tip]."""
    cum = xp.cumsum(q, axis=-1)
    steps = [rotate(cum[..., j], xp.asarray(leg.offsets[j]), xp) for j in range(3)]
    hip = xp.broadcast_to(xp.asarray(leg.hip), steps[0].shape)
    points = [hip]
    for step in steps:
        points.append(points[-1] + step)
    return xp.stack(points, axis=-2)


def foot_tip(leg: Leg, q, xp=np):
    """Foot tip (capsule end centre) in the torso frame, (..., 2)."""
    return leg_points(leg, q, xp)[..., 3, :]


def tip_jacobian(leg: Leg, q, xp=np):
    """d tip / d q in the torso frame, (..., 2, 3)."""
    points = leg_points(leg, q, xp)
    lever = points[..., 3:4, :] - points[..., :3, :]  # (..., 3, 2) tip minus joint positions
    return xp.stack([lever[..., 1], -lever[..., 0]], axis=-2)


def world_from_torso(root, p, xp=np):
    """Torso-frame points p (..., 2) to world (x, z); root (..., 3) = (x, z, pitch) of the torso origin."""
    return root[..., :2] + rotate(root[..., 2], p, xp)


def torso_from_world(root, p, xp=np):
    """Inverse of `world_from_torso`."""
    return rotate(-root[..., 2], p - root[..., :2], xp)


@dataclasses.dataclass(frozen=True)
class IKResult:
    q: np.ndarray  # (..., 3) joint angles
    reachable: np.ndarray  # (...,) bool: an exact solution within the joint limits exists
    error: np.ndarray  # (...,) distance from the achieved tip to the target, m


def inverse_kinematics(leg: Leg, target, n_foot_angles: int = 121) -> IKResult:
    """Joint angles placing the foot tip at `target` (..., 2), torso frame; see the module docstring."""
    target = np.asarray(target, dtype=float)
    a, b, c = leg.offsets
    q3 = np.linspace(leg.lower[2], leg.upper[2], n_foot_angles)
    d = b + rotate(q3, c)  # (G, 2) knee->tip for each foot angle
    t = target[..., None, :] - leg.hip  # (..., 1, 2) hip->target
    la, ld, lt = np.linalg.norm(a), np.linalg.norm(d, axis=-1), np.linalg.norm(t, axis=-1)
    cos_knee = (lt**2 - la**2 - ld**2) / (2 * la * ld)  # (..., G)
    exact = np.abs(cos_knee) <= 1.0
    knee = np.arccos(np.clip(cos_knee, -1.0, 1.0))
    candidates = []
    for branch in (1.0, -1.0):
        q2 = _wrap(branch * knee - planar_angle(a) + planar_angle(d))
        q1 = _wrap(planar_angle(a + rotate(q2, d)) - planar_angle(t))
        candidates.append(np.stack([q1, q2, np.broadcast_to(q3, q1.shape)], axis=-1))
    q = np.concatenate(candidates, axis=-2)  # (..., 2G, 3)
    exact = np.concatenate([exact, exact], axis=-1)
    within = np.all((q >= leg.lower) & (q <= leg.upper), axis=-1)
    energy = np.sum(leg.stiffness * q**2, axis=-1)
    clipped = np.clip(q, leg.lower, leg.upper)
    miss = np.linalg.norm(foot_tip(leg, clipped) - target[..., None, :], axis=-1)
    valid = exact & within
    score = np.where(valid, energy, np.inf)
    fallback = miss + 1e-6 * energy  # closest reachable tip, then least energy
    best = np.where(np.any(valid, axis=-1), np.argmin(score, axis=-1), np.argmin(fallback, axis=-1))
    q_best = np.take_along_axis(clipped, best[..., None, None], axis=-2)[..., 0, :]
    error = np.linalg.norm(foot_tip(leg, q_best) - target, axis=-1)
    return IKResult(q=q_best, reachable=np.any(valid, axis=-1), error=error)


def _wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi
