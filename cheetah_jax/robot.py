"""The single-rigid-body robot, with every default derived from the MJCF of the RL environment it plans for
(``robot.model``: Brax's stock ``halfcheetah`` or ``halfcheetah_v5`` on Gymnasium's model; ``robot.mjcf`` for another).

The planner models the cheetah as one rigid body (mass m, pitch inertia I about the centre of mass r) with two
massless point feet. So that plans fit the robot the RL part runs, the numbers come from the model itself
(:mod:`cheetah_jax.mjcf` reads them with ``mujoco`` at q = 0):

* m, I, r and the hips and contact points as :mod:`cheetah_jax.mjcf` states; ``com_offset`` is r from the torso
  origin in the torso frame; the leg reach is the hip-to-contact distance with the leg straight (q = 0);
* a foot's stance point lies ``stance_depth`` of the way from hip to straight-leg contact point;
* the kinematic boxes and the bounds follow ``robot.limits``. ``"seed"`` (the planning tasks' robot): each foot's
  box is centred on its stance point and measures ``box_fraction`` x the shorter leg's reach (every corner within
  the reach of the hip); the force, foot speed and body speed bounds are the seed's (``SEED_BOUNDS``).
  ``"mjcf"`` (the Brax-facing robot of the gaits and demonstrations): each foot's own box, the largest inside its
  reachable set over the joint ranges that contains the common box (the largest of one size for both feet that
  holds each stance point); a size set per foot sits about that foot's own box's centre; with ``robot.box_size``
  set, that size sits about the common box's centres (the robot of the plans made before the boxes were per
  foot); with ``robot.box_height`` set, each foot's widest box of that height in its reachable set instead (the
  running box: the longest sweep a stance foot can make, :func:`cheetah_jax.leg_limits.widest_box`). Then the
  actuators' force bound (:mod:`cheetah_jax.leg_limits`), a body speed bound of
  ``MJCF_BODY_SPEED`` and a foot speed bound of twice it (a swing foot moves with the body and sweeps back over
  the stride relative to it).
* a derived box fills only a foot the config gives no size: ``robot.box_size`` when both feet get one size (the
  seed's), else ``robot.box_size_<foot>``; so a seed config resolves to the very numbers it did before the boxes
  were per foot.

Positions are planar (x forward, y up); body-frame values are relative to r.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from cheetah_jax.config import ConfigError, PlanConfig, RobotConfig
from cheetah_jax.config.plan import SEED_BOUNDS
from cheetah_jax.mjcf import mjcf_geometry, model_xml

FEET = ("front", "hind")  # the order of every per-foot array of the program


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
    for foot in FEET:
        hip = np.array(getattr(cfg, f"hip_{foot}") or np.subtract(geo.hip[foot], com))
        straight = np.subtract(geo.contact_point[foot], com)
        reach = getattr(cfg, f"leg_reach_{foot}") or float(np.linalg.norm(straight - hip))
        direction = (straight - hip) / np.linalg.norm(straight - hip)
        stance[foot] = hip + cfg.stance_depth * reach * direction
        values |= {f"hip_{foot}": tuple(hip), f"leg_reach_{foot}": reach, f"foot_center_{foot}": tuple(stance[foot])}
    if cfg.limits == "seed":
        shorter_reach = min(values["leg_reach_front"], values["leg_reach_hind"])
        size = tuple(shorter_reach * np.asarray(cfg.box_fraction))
        boxes = {foot: (size, tuple(stance[foot])) for foot in FEET}
        values |= {k: v for k, v in SEED_BOUNDS.items() if k != "max_body_speed"}
    else:
        common, own, force = mjcf_limits(xml, tuple(com), tuple(tuple(stance[f]) for f in FEET))
        if cfg.box_height is not None:
            boxes = running_boxes(xml, tuple(com), cfg.box_height)
        else:
            boxes = common if cfg.box_size is not None else own
        values |= {"max_force_body_weights": force / (geo.mass * geo.gravity),
                   "max_foot_speed": 2.0 * cfg.body_speed_bound}
    values |= {f"foot_center_{foot}": centre for foot, (_, centre) in boxes.items()}
    unsized = {foot: boxes[foot][0] for foot in FEET if cfg.box_size_of(foot) is None}
    if len(unsized) == 2 and unsized["front"] == unsized["hind"]:
        values["box_size"] = unsized["front"]
    else:
        values |= {f"box_size_{foot}": size for foot, size in unsized.items()}
    filled = {k: (v if getattr(cfg, k) is None else getattr(cfg, k)) for k, v in values.items()}
    filled = {k: tuple(float(x) for x in v) if isinstance(v, tuple) else float(v) for k, v in filled.items()}
    # the resolved robot holds the box's numbers, as for every derived value (box_height beside them would size it twice)
    return dataclasses.replace(cfg, **filled, box_height=None)


@functools.lru_cache(maxsize=4)
def mjcf_limits(xml: str, com_offset: tuple[float, float], stance: tuple[tuple[float, float], ...]):
    """``robot.limits = "mjcf"``: (common boxes, per-foot boxes, force bound in N) from :mod:`cheetah_jax.leg_limits`,
    each box set as {foot: ((width, height), centre)}; ``stance`` holds the front and hind stance points."""
    from cheetah_jax import leg_limits

    reaches = reachable_sets(xml, com_offset)
    points = dict(zip(FEET, map(np.asarray, stance)))
    force = max(leg_limits.force_capacity(xml, foot) for foot in reaches)
    return (_as_tuples(leg_limits.inscribed_box(reaches, points)),
            _as_tuples(leg_limits.per_foot_boxes(reaches, points)), force)


@functools.lru_cache(maxsize=4)
def running_boxes(xml: str, com_offset: tuple[float, float], height: float) -> dict:
    """``robot.box_height``: each foot's widest box of that height in its reachable set, {foot: ((width, height),
    centre)} (:func:`cheetah_jax.leg_limits.widest_box`)."""
    from cheetah_jax import leg_limits

    return _as_tuples({foot: leg_limits.widest_box(reach, height)
                       for foot, reach in reachable_sets(xml, com_offset).items()})


def _as_tuples(boxes: dict) -> dict:
    """{foot: ((width, height), centre)} as tuples of floats (hashable, and as the config stores them)."""
    return {foot: (tuple(map(float, size)), tuple(map(float, centre))) for foot, (size, centre) in boxes.items()}


@functools.lru_cache(maxsize=4)
def reachable_sets(xml: str, com_offset: tuple[float, float]) -> dict:
    """Each foot's :class:`cheetah_jax.leg_limits.ReachableSet` (body frame, from the CoM at ``com_offset``)."""
    from cheetah_jax import leg_limits

    return {foot: leg_limits.reachable_set(xml, foot, com_offset) for foot in FEET}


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
    corners = np.array([[sx, sy] for sx in (-1, 1) for sy in (-1, 1)])
    for foot in FEET:
        hip = np.asarray(getattr(robot, f"hip_{foot}"))
        center = np.asarray(getattr(robot, f"foot_center_{foot}"))
        reach = getattr(robot, f"leg_reach_{foot}")
        size, key = robot.box_size_of(foot), robot.box_key_of(foot)
        farthest = float(np.max(np.linalg.norm(center + corners * np.asarray(size) / 2 - hip, axis=1)))
        if farthest > reach + 1e-9:
            raise ConfigError(
                f"{key} = {list(size)} cannot hold the {foot} foot: a box corner lies {farthest:.3f} m from the "
                f"hip, beyond the leg reach {reach:.3f} m; shrink {key} or raise the box (robot.stance_depth / "
                f"robot.foot_center_{foot})")


def check_box_in_reachable_sets(robot: RobotConfig) -> None:
    """``robot.limits = "mjcf"``: each foot's box must lie inside the foot's reachable set over the joint ranges."""
    reaches = reachable_sets(robot.mjcf or str(model_xml(robot.model)), tuple(robot.com_offset))
    for foot, reach in reaches.items():
        center = np.asarray(getattr(robot, f"foot_center_{foot}"))
        size, key = robot.box_size_of(foot), robot.box_key_of(foot)
        if not reach.holds_box(center, np.asarray(size) / 2):
            raise ConfigError(
                f"{key} = {list(size)} about robot.foot_center_{foot} = {[round(float(v), 3) for v in center]} "
                f"leaves the {foot} foot's reachable set over the joint ranges (robot.limits = 'mjcf'): shrink "
                f"{key} or move the box")
