"""Robot limits the MJCF's legs justify (``robot.limits = "mjcf"``, :func:`cheetah_jax.robot.resolve_robot`).

* **Reachable set** of a foot: the contact points p(q) = tip(q) - (0, radius) - CoM, body frame, over the joint
  ranges (the forward kinematics the tracker's IK inverts, :mod:`cheetah_jax.kinematics`), rasterised
  on a ``cell`` grid from a ``samples``^3 lattice of the range box; a cell is reachable when a lattice point lands
  in it. The leg is a crescent about its hip, so its bounding box is mostly unreachable.
* **Kinematic box**: the program holds one box size for both feet, each about its own centre. The box is the
  largest-area rectangle of one size that fits, for each foot, inside that foot's reachable set and contains the
  foot's stance point (``stance_depth`` down the straight leg); its centre per foot is where it fits.
* **Force bound**: the largest vertical ground force a leg's actuators hold at q = 0. A force F e_y at the contact
  point needs joint torques tau = J^T F e_y = F J_y, and actuator j gives at most gear_j at full action, so
  F_max = min_j gear_j / |J_yj|; the bound is the stronger leg's (a bound below what either leg can do would forbid
  real motions).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cheetah_jax.config import ConfigError

FEET_TO_LEGS = {"front": "front", "hind": "back"}  # planner foot -> kinematics leg


@dataclasses.dataclass(frozen=True)
class ReachableSet:
    """Cells of side ``cell`` (m); cell (i, j) covers [origin + (i, j) cell, origin + (i + 1, j + 1) cell)."""

    cells: np.ndarray  # (nx, ny) bool
    origin: np.ndarray  # (2,) body frame, from the CoM (m)
    cell: float

    def index(self, point) -> np.ndarray:
        return np.floor((np.asarray(point) - self.origin) / self.cell).astype(int)

    def holds_box(self, center, half) -> bool:
        """Whether every cell the box [center - half, center + half] touches is reachable."""
        lo, hi = self.index(np.asarray(center) - half), self.index(np.asarray(center) + half)
        if np.any(lo < 0) or np.any(hi >= self.cells.shape):
            return False
        return bool(self.cells[lo[0]:hi[0] + 1, lo[1]:hi[1] + 1].all())


def _kinematics(xml: str):
    from cheetah_jax import kinematics as kin

    return kin, kin.load_model(xml)


def reachable_set(xml: str, foot: str, com_offset, cell: float = 0.005, samples: int = 101) -> ReachableSet:
    """The foot's reachable set (module docstring)."""
    kin, model = _kinematics(xml)
    leg = model.leg(FEET_TO_LEGS[foot])
    axes = [np.linspace(lo, hi, samples) for lo, hi in zip(leg.lower, leg.upper)]
    q = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    points = kin.foot_tip(leg, q) - np.array([0.0, model.foot_radius]) - np.asarray(com_offset)
    origin = points.min(axis=0)
    index = np.floor((points - origin) / cell).astype(int)
    cells = np.zeros(index.max(axis=0) + 1, bool)
    cells[index[:, 0], index[:, 1]] = True
    return ReachableSet(cells, origin, cell)


def widest_boxes(reach: ReachableSet, point) -> dict[int, tuple[int, int, int]]:
    """For every box height h (cells): the widest box of that height inside ``reach`` whose cells include the one
    holding ``point``, as (width, first column, first row) in cells; heights no such box has are absent."""
    px, py = reach.index(point)
    ny = reach.cells.shape[1]
    boxes = {}
    for h in range(1, ny + 1):
        best = (0, 0, 0)
        for row in range(max(0, py - h + 1), min(py, ny - h) + 1):
            column_full = reach.cells[:, row:row + h].all(axis=1)
            if not column_full[px]:
                continue
            left, right = px - _leading(column_full[px::-1]) + 1, px + _leading(column_full[px:])
            if right - left > best[0]:
                best = (right - left, left, row)
        if best[0] == 0:
            break
        boxes[h] = best
    return boxes


def _leading(mask: np.ndarray) -> int:
    """How many entries of ``mask`` are True before its first False."""
    return int(mask.size if mask.all() else np.argmin(mask))


def inscribed_box(reaches: dict[str, ReachableSet], stance: dict[str, np.ndarray]):
    """The kinematic box (module docstring): ((width, height), {foot: centre}) in m, body frame."""
    widest = {foot: widest_boxes(reaches[foot], stance[foot]) for foot in reaches}
    heights = set.intersection(*(set(w) for w in widest.values()))
    if not heights:
        raise ConfigError("no box holds every foot's stance point inside its reachable set: the stance point "
                          "(robot.stance_depth) lies outside a leg's reach over the joint ranges")
    height = max(heights, key=lambda h: h * min(w[h][0] for w in widest.values()))
    width = min(w[height][0] for w in widest.values())
    centers = {}
    for foot, reach in reaches.items():
        full, left, row = widest[foot][height]
        px = reach.index(stance[foot])[0]
        left = int(np.clip(px - width // 2, left, left + full - width))  # as near the stance point as it fits
        centers[foot] = reach.origin + reach.cell * np.array([left + width / 2, row + height / 2])
    # one cell less on each side: the box is then inside the cells, not on their edges
    return (reach.cell * (width - 2), reach.cell * (height - 2)), centers


def force_capacity(xml: str, foot: str) -> float:
    """Largest vertical ground force (N) the leg's actuators hold at q = 0 (module docstring)."""
    import mujoco

    from cheetah_jax.io import silence_fd

    kin, model = _kinematics(xml)
    leg = model.leg(FEET_TO_LEGS[foot])
    with silence_fd(2):  # the MJCF's deprecated `settotalmass` warns at compile time
        compiled = mujoco.MjModel.from_xml_path(xml)
    by_qpos = {int(compiled.jnt_qposadr[compiled.actuator_trnid[a, 0]]): compiled.actuator_gear[a, 0]
               for a in range(compiled.nu)}
    gear = np.array([by_qpos[i] for i in leg.qpos_index])
    lever = np.abs(kin.tip_jacobian(leg, np.zeros(3))[1])  # the contact point sits a fixed radius below the tip
    return float(np.min(gear / np.maximum(lever, 1e-12)))
