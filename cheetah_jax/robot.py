"""The single-rigid-body robot, with every default derived from the MJCF of the RL environment it plans for
(``robot.model``: Brax's stock ``halfcheetah`` or ``halfcheetah_v5`` on Gymnasium's model; ``robot.mjcf`` for another).

The planner models the cheetah as one rigid body (mass m, pitch inertia I about the centre of mass r) with two
massless point feet. So that plans fit the robot the RL part runs, the numbers come from the model itself,
compiled with ``mujoco`` at q = 0 (each derivation is one function below, its docstring the math):

* m = total mass; I = composite pitch inertia of all bodies about the composite CoM (parallel-axis theorem);
* r is the composite CoM; ``com_offset`` is its position from the torso origin in the torso frame;
* hips are the thigh joint anchors; a foot's contact point is the lower tip of its foot capsule, one radius
  below the tip centre; the leg reach is the hip-to-contact distance with the leg straight (q = 0);
* the kinematic box: each foot's box is centred ``stance_depth`` of the way from hip to straight-leg contact point
  and is the largest box about that centre inside the foot's sweep, the bounds of its contact point over the
  joint ranges (:func:`foot_sweep`, :func:`box_within_sweeps`);
* the force bound: the largest vertical ground force a leg's actuators hold at q = 0 (:func:`leg_force_capacity`);
* the speed bounds: the body's speed over a still stance foot, and a swing foot's on top of it, with every joint
  at its no-load speed gear / damping (:func:`leg_sweep_speed`).

Positions are planar (x forward, y up); body-frame values are relative to r.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
from pathlib import Path

import numpy as np

from cheetah_jax.config import ConfigError, PlanConfig, RobotConfig
from cheetah_jax.io import silence_fd

_FEET = {"front": ("fthigh", "ffoot"), "hind": ("bthigh", "bfoot")}


#: Where each RL environment's MJCF lives: (package, path inside it). Both models have the same bodies, masses and
#: geometry (they differ in which geoms collide and in the contact solver), so they give the same robot numbers.
MODEL_XML = {"halfcheetah": ("brax", "envs/assets/half_cheetah.xml"),
             "halfcheetah_v5": ("gymnasium", "envs/mujoco/assets/half_cheetah.xml")}


def model_xml(model: str = "halfcheetah") -> Path:
    """The MJCF of the RL environment ``model``, located without importing its package (slow and noisy)."""
    package, inside = MODEL_XML[model]
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        raise ConfigError(f"{package} is not installed: install the project (pip install -e .) or set robot.mjcf")
    return Path(next(iter(spec.submodule_search_locations))) / inside


def brax_half_cheetah_xml() -> Path:
    """Brax's half-cheetah MJCF (the stock ``halfcheetah`` environment's)."""
    return model_xml("halfcheetah")


@dataclasses.dataclass(frozen=True)
class MjcfGeometry:
    """Values read off the compiled model at q = 0 (planar: (x, z) becomes (x, y))."""

    mass: float
    pitch_inertia: float
    gravity: float
    friction: float
    com_offset: tuple[float, float]
    hip: dict[str, tuple[float, float]]  # torso frame, from the torso origin
    contact_point: dict[str, tuple[float, float]]  # torso frame, from the torso origin, q = 0
    sweep: dict[str, tuple[tuple[float, float], tuple[float, float]]]  # (lower, upper) corner, as contact_point
    force_capacity: dict[str, float]  # N, largest vertical ground force the leg holds at q = 0
    sweep_speed: dict[str, float]  # m/s, fastest the foot moves forward relative to the torso at q = 0


class _Leg:
    """One leg of the compiled model: its joints, gears and damping, and its contact point as a function of q."""

    def __init__(self, model, foot: str):
        import mujoco

        self.model, self.data = model, mujoco.MjData(model)
        thigh, foot_geom = _FEET[foot]
        self.joints = [model.joint(thigh).id + i for i in range(3)]  # thigh, shin, foot: consecutive in the MJCF
        actuators = {int(model.actuator_trnid[a, 0]): a for a in range(model.nu)}
        self.gear = np.array([model.actuator_gear[actuators[j], 0] for j in self.joints])
        self.damping = np.array([model.dof_damping[model.jnt_dofadr[j]] for j in self.joints])
        self.range = np.array([model.jnt_range[j] for j in self.joints])
        self.geom = model.geom(foot_geom).id
        self.torso = model.body("torso").id
        self.set(np.zeros(3))
        self.lower_end = int(np.argmin([self._ends()[i][2] for i in range(2)]))  # the end below at q = 0

    def _ends(self):
        radius, half_length = self.model.geom_size[self.geom][:2]
        axis = self.data.geom_xmat[self.geom].reshape(3, 3)[:, 2]
        return [self.data.geom_xpos[self.geom] + s * half_length * axis for s in (1.0, -1.0)]

    def set(self, q) -> None:
        import mujoco

        self.data.qpos[:] = 0.0
        for j, value in zip(self.joints, q):
            self.data.qpos[self.model.jnt_qposadr[j]] = value
        mujoco.mj_kinematics(self.model, self.data)

    def contact(self, q) -> np.ndarray:
        """Contact point (x, y), torso frame from the torso origin: the lower capsule end one radius lower."""
        self.set(q)
        point = self._ends()[self.lower_end] - np.array([0.0, 0.0, self.model.geom_size[self.geom][0]])
        return (point - self.data.xpos[self.torso])[[0, 2]]

    def jacobian(self, q, step: float = 1e-6) -> np.ndarray:
        """d contact / d (thigh, shin, foot angle), (2, 3), by central differences of :meth:`contact`."""
        q = np.asarray(q, float)
        return np.stack([(self.contact(q + step * e) - self.contact(q - step * e)) / (2 * step)
                         for e in np.eye(3)], axis=1)


def foot_sweep(leg: _Leg, grid: int = 15) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the foot's contact point p(q) over the joint ranges: for each axis i and side,
    ``min / max { p_i(q) : lower_j <= q_j <= upper_j }``, searched on a ``grid``^3 lattice of the range box and
    refined by a bounded local optimisation (L-BFGS-B) from the lattice's best point, so interior extremes
    between lattice points are found too. Returns (lower corner, upper corner)."""
    from scipy.optimize import minimize

    axes = [np.linspace(lo, hi, grid) for lo, hi in leg.range]
    lattice = np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)
    points = np.array([leg.contact(q) for q in lattice])
    corners = np.zeros((2, 2))
    for side, sign in ((0, 1.0), (1, -1.0)):
        for axis in (0, 1):
            start = lattice[np.argmin(sign * points[:, axis])]
            best = minimize(lambda q: sign * leg.contact(q)[axis], start, method="L-BFGS-B", bounds=leg.range)
            corners[side, axis] = min(sign * points[:, axis].min(), best.fun) * sign
    return corners[0], corners[1]


def leg_force_capacity(leg: _Leg) -> float:
    """Largest vertical ground force F (N) the leg holds at q = 0: a force F e_y at the contact point needs the
    joint torques tau = J^T F e_y = F J_y (J the contact point's Jacobian), and each actuator gives at most
    |tau_j| <= gear_j at full action, so F_max = min_j gear_j / |J_yj| (passive springs exert nothing at q = 0)."""
    lever = np.abs(leg.jacobian(np.zeros(3))[1])
    return float(np.min(leg.gear / np.maximum(lever, 1e-12)))


def leg_sweep_speed(leg: _Leg) -> float:
    """Fastest forward speed (m/s) of the contact point relative to the torso at q = 0: joint j turns at most at
    its no-load speed omega_j = gear_j / damping_j (there the joint damping consumes the whole actuator torque),
    so |v_x| <= sum_j |J_xj| omega_j. A stance foot is still, so this also bounds the body's speed over it."""
    if np.any(leg.damping <= 0):
        raise ConfigError("the MJCF's leg joints have no damping, so no joint speed limit follows from it: "
                          "set robot.max_body_speed and robot.max_foot_speed")
    return float(np.abs(leg.jacobian(np.zeros(3))[0]) @ (leg.gear / leg.damping))


def box_within_sweeps(centers: dict[str, np.ndarray], sweeps: dict[str, tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Largest (width, height) of a box centred on each foot's ``centers[foot]`` that lies inside every foot's
    sweep [lower, upper] (one size for both feet, as the program has): per axis,
    ``2 min_foot min(c - lower, upper - c)``."""
    half = [np.minimum(centers[f] - sweeps[f][0], sweeps[f][1] - centers[f]) for f in centers]
    return 2.0 * np.min(half, axis=0)


@functools.lru_cache(maxsize=4)
def mjcf_geometry(path: str | None = None) -> MjcfGeometry:
    import mujoco

    xml = Path(path) if path else brax_half_cheetah_xml()
    with silence_fd(2):  # the MJCF's deprecated `settotalmass` makes MuJoCo print a warning at compile time
        model = mujoco.MjModel.from_xml_path(str(xml))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    torso = model.body("torso").id
    origin = data.xpos[torso][[0, 2]]
    bodies = range(1, model.nbody)
    mass = float(sum(model.body_mass[b] for b in bodies))
    com = sum(model.body_mass[b] * data.xipos[b] for b in bodies) / mass
    inertia = 0.0
    for b in bodies:
        rot = data.ximat[b].reshape(3, 3)
        inertia_world = rot @ np.diag(model.body_inertia[b]) @ rot.T
        arm = data.xipos[b] - com
        inertia += inertia_world[1, 1] + model.body_mass[b] * (arm[0] ** 2 + arm[2] ** 2)
    hips, contacts, sweeps, forces, speeds = {}, {}, {}, {}, {}
    for foot, (thigh, _) in _FEET.items():
        hips[foot] = tuple(float(v) for v in data.xanchor[model.joint(thigh).id][[0, 2]] - origin)
        leg = _Leg(model, foot)
        contacts[foot] = tuple(float(v) for v in leg.contact(np.zeros(3)))
        lower, upper = foot_sweep(leg)
        sweeps[foot] = (tuple(float(v) for v in lower), tuple(float(v) for v in upper))
        forces[foot] = leg_force_capacity(leg)
        speeds[foot] = leg_sweep_speed(leg)
    floor = model.geom("floor").id
    return MjcfGeometry(
        mass=mass,
        pitch_inertia=float(inertia),
        gravity=float(-model.opt.gravity[2]),
        friction=float(model.geom_friction[floor][0]),
        com_offset=tuple(float(v) for v in com[[0, 2]] - origin),
        hip=hips,
        contact_point=contacts,
        sweep=sweeps,
        force_capacity=forces,
        sweep_speed=speeds,
    )


def resolve_robot(cfg: RobotConfig) -> RobotConfig:
    """Return ``cfg`` with every ``None`` replaced by the value derived from the MJCF.

    Bounds the program holds once for both feet take the stronger leg's value (a bound that cut what either leg
    can do would forbid real motions; the demonstrations feed no planned force forward): the force bound is the
    larger leg force capacity in body weights, the body speed bound the faster leg sweep speed, and a foot's
    speed bound the body's plus its leg's sweep (a swing foot moves with the body and relative to it)."""
    geo = mjcf_geometry(cfg.mjcf or str(model_xml(cfg.model)))
    com = np.array(cfg.com_offset if cfg.com_offset is not None else geo.com_offset)
    sweep_speed = max(geo.sweep_speed.values())
    values: dict[str, object] = {
        "mass": geo.mass, "pitch_inertia": geo.pitch_inertia, "gravity": geo.gravity,
        "friction": geo.friction, "com_offset": tuple(com),
        "max_force_body_weights": max(geo.force_capacity.values()) / (geo.mass * geo.gravity),
        "max_body_speed": sweep_speed, "max_foot_speed": 2.0 * sweep_speed,
    }
    centers, sweeps = {}, {}
    for foot in ("front", "hind"):
        hip = np.array(getattr(cfg, f"hip_{foot}") or np.subtract(geo.hip[foot], com))
        straight = np.subtract(geo.contact_point[foot], com)
        reach = getattr(cfg, f"leg_reach_{foot}") or float(np.linalg.norm(straight - hip))
        direction = (straight - hip) / np.linalg.norm(straight - hip)
        center = getattr(cfg, f"foot_center_{foot}")
        if center is None:
            center = hip + cfg.stance_depth * reach * direction
        centers[foot] = np.asarray(center)
        sweeps[foot] = tuple(np.subtract(corner, com) for corner in geo.sweep[foot])
        values |= {f"hip_{foot}": tuple(hip), f"leg_reach_{foot}": reach, f"foot_center_{foot}": tuple(center),
                   f"sweep_{foot}": tuple(np.concatenate(sweeps[foot]))}
    values["box_size"] = cfg.box_size or tuple(box_within_sweeps(centers, sweeps))
    filled = {k: (v if getattr(cfg, k) is None else getattr(cfg, k)) for k, v in values.items()}
    filled = {k: tuple(float(x) for x in v) if isinstance(v, tuple) else float(v) for k, v in filled.items()}
    return dataclasses.replace(cfg, **filled)


def resolve_plan_config(cfg: PlanConfig) -> PlanConfig:
    """``cfg`` with every derived robot value filled from the MJCF, re-checked (validity, the task's speed, the box
within the sweep)."""
    resolved = dataclasses.replace(cfg, robot=resolve_robot(cfg.robot))
    resolved.validate()
    resolved.robot.validate()
    check_box_within_sweep(resolved.robot)
    return resolved


def check_box_within_sweep(robot: RobotConfig) -> None:
    """Every point of each foot's kinematic box must lie within the foot's sweep (its contact point's bounds over
    the joint ranges, ``robot.sweep_<foot>`` = (x_lo, y_lo, x_hi, y_hi), body frame)."""
    half = np.asarray(robot.box_size) / 2
    for foot in ("front", "hind"):
        center = np.asarray(getattr(robot, f"foot_center_{foot}"))
        sweep = np.asarray(getattr(robot, f"sweep_{foot}"))
        lower, upper = sweep[:2], sweep[2:]
        if np.any(center - half < lower - 1e-9) or np.any(center + half > upper + 1e-9):
            raise ConfigError(
                f"robot.box_size = {list(robot.box_size)} cannot hold the {foot} foot: the box about its centre "
                f"{[round(float(v), 3) for v in center]} reaches beyond the foot's sweep over the joint ranges, x in "
                f"[{lower[0]:.3f}, {upper[0]:.3f}] and y in [{lower[1]:.3f}, {upper[1]:.3f}] m (body frame); "
                f"shrink robot.box_size or move the box (robot.stance_depth / robot.foot_center_{foot})")
