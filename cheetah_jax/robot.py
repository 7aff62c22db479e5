"""The single-rigid-body robot, with every default derived from the MJCF of the RL environment it plans for
(``robot.model``: Brax's stock ``halfcheetah`` or ``halfcheetah_v5`` on Gymnasium's model; ``robot.mjcf`` for another).

The planner models the cheetah as one rigid body (mass m, pitch inertia I about the centre of mass r) with two
massless point feet. So that plans fit the robot the RL part runs, the numbers come from the model itself
(:mod:`cheetah_jax.mjcf` reads them with ``mujoco`` at q = 0):

* m, I, r and the hips and contact points as :mod:`cheetah_jax.mjcf` states; ``com_offset`` is r from the torso
  origin in the torso frame; the leg reach is the hip-to-contact distance with the leg straight (q = 0);
* a foot's stance point lies ``stance_depth`` of the way from hip to straight-leg contact point;
* the kinematic box and the bounds follow ``robot.limits``. ``"seed"`` (the planning tasks' robot): each foot's
  box is centred on its stance point and measures ``box_fraction`` x the shorter leg's reach (every corner within
  the reach of the hip); the force, foot speed and body speed bounds are the seed's (``SEED_BOUNDS``).
  ``"mjcf"`` (the Brax-facing robot of the gaits and demonstrations): the largest box inside each foot's reachable
  set over the joint ranges that holds its stance point, the actuators' force bound
  (:mod:`cheetah_jax.leg_limits`), a body speed bound of ``MJCF_BODY_SPEED`` and a foot speed bound of twice it
  (a swing foot moves with the body and sweeps back over the stride relative to it).

Positions are planar (x forward, y up); body-frame values are relative to r.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from cheetah_jax.config import ConfigError, PlanConfig, RobotConfig
from cheetah_jax.config.plan import SEED_BOUNDS
from cheetah_jax.mjcf import mjcf_geometry, model_xml

def resolve_robot(cfg: RobotConfig) -> RobotConfig:
    """Return ``cfg`` with every ``None`` replaced by the value derived from the MJCF (module docstring)."""
    xml = cfg.mjcf or str(model_xml(cfg.model))
    geo = mjcf_geometry(xml)
    com = np.array(cfg.com_offset if cfg.com_offset is not None else geo.com_offset)
    values: dict[str, object] = {
        "mass": geo.mass, "pitch_inertia": geo.pitch_inertia, "gravity": geo.gravity,
        "friction": geo.friction, "com_offset": tuple(com), "max_body_speed": cfg.body_speed_bound,
    }
    stance = {}
    for foot in ("front", "hind"):
        hip = np.array(getattr(cfg, f"hip_{foot}") or np.subtract(geo.hip[foot], com))
        straight = np.subtract(geo.contact_point[foot], com)
        reach = getattr(cfg, f"leg_reach_{foot}") or float(np.linalg.norm(straight - hip))
        direction = (straight - hip) / np.linalg.norm(straight - hip)
        stance[foot] = hip + cfg.stance_depth * reach * direction
        values |= {f"hip_{foot}": tuple(hip), f"leg_reach_{foot}": reach, f"foot_center_{foot}": tuple(stance[foot])}
    if cfg.limits == "seed":
        shorter_reach = min(values["leg_reach_front"], values["leg_reach_hind"])
        values["box_size"] = tuple(shorter_reach * np.asarray(cfg.box_fraction))
        values |= {k: v for k, v in SEED_BOUNDS.items() if k != "max_body_speed"}
    else:
        box, centers, force = mjcf_limits(xml, tuple(com), tuple(tuple(stance[f]) for f in ("front", "hind")))
        values |= {"box_size": box, "foot_center_front": centers[0], "foot_center_hind": centers[1],
                   "max_force_body_weights": force / (geo.mass * geo.gravity),
                   "max_foot_speed": 2.0 * cfg.body_speed_bound}
    filled = {k: (v if getattr(cfg, k) is None else getattr(cfg, k)) for k, v in values.items()}
    filled = {k: tuple(float(x) for x in v) if isinstance(v, tuple) else float(v) for k, v in filled.items()}
    return dataclasses.replace(cfg, **filled)


@functools.lru_cache(maxsize=4)
def mjcf_limits(xml: str, com_offset: tuple[float, float], stance: tuple[tuple[float, float], ...]):
    """``robot.limits = "mjcf"``: (box size, (front centre, hind centre), force bound in N), from
    :mod:`cheetah_jax.leg_limits`; ``stance`` holds the front and hind stance points."""
    from cheetah_jax import leg_limits

    reaches = reachable_sets(xml, com_offset)
    box, centers = leg_limits.inscribed_box(reaches, dict(zip(("front", "hind"), map(np.asarray, stance))))
    force = max(leg_limits.force_capacity(xml, foot) for foot in reaches)
    return (tuple(box), tuple(tuple(centers[f]) for f in ("front", "hind")), force)


@functools.lru_cache(maxsize=4)
def reachable_sets(xml: str, com_offset: tuple[float, float]) -> dict:
    """Each foot's :class:`cheetah_jax.leg_limits.ReachableSet` (body frame, from the CoM at ``com_offset``)."""
    from cheetah_jax import leg_limits

    return {foot: leg_limits.reachable_set(xml, foot, com_offset) for foot in ("front", "hind")}


def resolve_plan_config(cfg: PlanConfig) -> PlanConfig:
    """``cfg`` with every derived robot value filled from the MJCF, re-checked (validity and reach of the box)."""
    resolved = dataclasses.replace(cfg, robot=resolve_robot(cfg.robot))
    resolved.robot.validate()
    if resolved.robot.limits == "seed":
        check_box_reachable(resolved.robot)
    else:  # the reachable set is the finer test: the bent leg reaches past the straight leg's length
        check_box_in_reachable_sets(resolved.robot)
    return resolved


def check_box_reachable(robot: RobotConfig) -> None:
    """Every point of each foot's kinematic box must be within the leg's reach of its hip."""
    half = np.asarray(robot.box_size) / 2
    corners = np.array([[sx, sy] for sx in (-1, 1) for sy in (-1, 1)]) * half
    for foot in ("front", "hind"):
        hip = np.asarray(getattr(robot, f"hip_{foot}"))
        center = np.asarray(getattr(robot, f"foot_center_{foot}"))
        reach = getattr(robot, f"leg_reach_{foot}")
        farthest = float(np.max(np.linalg.norm(center + corners - hip, axis=1)))
        if farthest > reach + 1e-9:
            raise ConfigError(
                f"robot.box_size = {list(robot.box_size)} cannot hold the {foot} foot: a box corner lies "
                f"{farthest:.3f} m from the hip, beyond the leg reach {reach:.3f} m; shrink robot.box_size "
                f"or raise the box (robot.stance_depth / robot.foot_center_{foot})")


def check_box_in_reachable_sets(robot: RobotConfig) -> None:
    """``robot.limits = "mjcf"``: each foot's box must lie inside the foot's reachable set over the joint ranges."""
    reaches = reachable_sets(robot.mjcf or str(model_xml(robot.model)), tuple(robot.com_offset))
    half = np.asarray(robot.box_size) / 2
    for foot, reach in reaches.items():
        center = np.asarray(getattr(robot, f"foot_center_{foot}"))
        if not reach.holds_box(center, half):
            raise ConfigError(
                f"robot.box_size = {list(robot.box_size)} about robot.foot_center_{foot} = "
                f"{[round(float(v), 3) for v in center]} leaves the {foot} foot's reachable set over the joint ranges "
                "(robot.limits = 'mjcf'): shrink robot.box_size or move the box")
