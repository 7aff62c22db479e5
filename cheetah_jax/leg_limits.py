"""Robot limits the MJCF's legs justify (``robot.limits = "mjcf"``, :func:`cheetah_jax.robot.resolve_robot`).

* **Reachable set** of a foot: the contact points p(q) = tip(q) - (0, radius) - CoM, body frame, over the joint
  ranges (the forward kinematics the tracker's IK inverts, :mod:`cheetah_jax.kinematics`), rasterised
  on a ``cell`` grid from a ``samples``^3 lattice of the range box; a cell is reachable when a lattice point lands
  in it. The leg is a crescent about its hip, so its bounding box is mostly unreachable.
* **Common box** (:func:`inscribed_box`): the largest-area rectangle of one size that fits, for each foot, inside
  that foot's reachable set and contains the foot's stance point (``stance_depth`` down the straight leg); its
  centre per foot is where it fits. One size for both feet: the foot with the smaller set decides it.
* **Per-foot box** (:func:`per_foot_boxes`, the default of ``robot.limits = "mjcf"``): for each foot alone, the
  largest-area rectangle inside its reachable set that contains that foot's common box: the foot's own largest
  box about its stance point that still allows every foot position the common box allows (its kinematics rows
  relax the common box's), grown where the foot's own set is larger.
* **Running box** (:func:`widest_box`, ``robot.box_height``): for each foot, the widest box of a given height
  anywhere in its reachable set: the longest sweep the foot can make at one depth range under the body, which is
  what a stance at speed needs (a stance foot sweeps speed x stance time). At 0.155 m on ``halfcheetah_v5`` these
  are the boxes where the best PPO policy's 8 m/s gait stands its feet (``configs/gaits_running_box.toml``).
* Boxes are searched on the cells: for each height h (cells) and each row span of h rows covering the core (the
  stance point's cell, or the common box's cells), the columns whose h cells are all reachable form runs; the run
  through the core is the widest box of that height. The box returned keeps one cell off the run's edges on each
  side, so it lies inside the cells, not on their edges.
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


def widest_boxes(reach: ReachableSet, core_lo, core_hi) -> dict[int, tuple[int, int, int]]:
    """For every box height h (cells): the widest box of that height inside ``reach`` whose cells include the core
    cells ``core_lo`` ..= ``core_hi`` (column, row, both ends included), as (width, first column, first row) in
    cells; heights no such box has are absent (cutting a box down to a lower height that still covers the core
    leaves a box, so the search stops at the first height without one)."""
    (lo_x, lo_y), (hi_x, hi_y) = core_lo, core_hi
    ny = reach.cells.shape[1]
    boxes = {}
    for h in range(hi_y - lo_y + 1, ny + 1):
        best = (0, 0, 0)
        for row in range(max(0, hi_y - h + 1), min(lo_y, ny - h) + 1):
            column_full = reach.cells[:, row:row + h].all(axis=1)
            if not column_full[lo_x:hi_x + 1].all():
                continue
            left, right = lo_x - _leading(column_full[lo_x::-1]) + 1, hi_x + _leading(column_full[hi_x:])
            if right - left > best[0]:
                best = (right - left, left, row)
        if best[0] == 0:
            break
        boxes[h] = best
    return boxes


def widest_box(reach: ReachableSet, height: float):
    """The running box (module docstring): ((width, height), centre) in m of the widest box at least ``height`` high
    inside ``reach`` (the lowest of the widest, if several)."""
    rows = int(np.ceil(height / reach.cell - 1e-9)) + 2  # _in_metres keeps one cell off each side
    best = (0, 0, 0)  # width, first column, first row, in cells
    for row in range(reach.cells.shape[1] - rows + 1):
        width, left = _longest_run(reach.cells[:, row:row + rows].all(axis=1))
        if width > best[0]:
            best = (width, left, row)
    if best[0] <= 2:
        raise ConfigError(f"robot.box_height = {height} m: no box that high fits inside the foot's reachable set over "
                          "its joint ranges; lower robot.box_height")
    return _in_metres(reach, best[0], rows, best[1], best[2])


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    """(length, start) of the longest run of True in ``mask`` (the first of the longest; (0, 0) if none)."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    starts, stops = edges[::2], edges[1::2]
    if starts.size == 0:
        return 0, 0
    longest = int(np.argmax(stops - starts))
    return int(stops[longest] - starts[longest]), int(starts[longest])


def _leading(mask: np.ndarray) -> int:
    """How many entries of ``mask`` are True before its first False."""
    return int(mask.size if mask.all() else np.argmin(mask))


def _in_metres(reach: ReachableSet, width: int, height: int, left: int, row: int):
    """((width, height), centre) in m of the box of cells [left, left + width) x [row, row + height), one cell
    less on each side (module docstring)."""
    centre = reach.origin + reach.cell * np.array([left + width / 2, row + height / 2])
    return (reach.cell * (width - 2), reach.cell * (height - 2)), centre


def _common_cells(reaches: dict[str, ReachableSet], stance: dict[str, np.ndarray]) -> dict[str, tuple[int, ...]]:
    """The common box in cells, per foot (width, height, first column, first row) (module docstring)."""
    point = {foot: reaches[foot].index(stance[foot]) for foot in reaches}
    widest = {foot: widest_boxes(reaches[foot], point[foot], point[foot]) for foot in reaches}
    heights = set.intersection(*(set(w) for w in widest.values()))
    if not heights:
        raise ConfigError("no box holds every foot's stance point inside its reachable set: the stance point "
                          "(robot.stance_depth) lies outside a leg's reach over the joint ranges")
    height = max(heights, key=lambda h: h * min(w[h][0] for w in widest.values()))
    width = min(w[height][0] for w in widest.values())
    cells = {}
    for foot in reaches:
        full, left, row = widest[foot][height]
        left = int(np.clip(point[foot][0] - width // 2, left, left + full - width))  # near the stance point
        cells[foot] = (width, height, left, row)
    return cells


def inscribed_box(reaches: dict[str, ReachableSet], stance: dict[str, np.ndarray]):
    """The common box (module docstring): {foot: ((width, height), centre)} in m, body frame, one size for all."""
    return {foot: _in_metres(reaches[foot], *cells) for foot, cells in _common_cells(reaches, stance).items()}


def per_foot_boxes(reaches: dict[str, ReachableSet], stance: dict[str, np.ndarray]):
    """Each foot's own box (module docstring): {foot: ((width, height), centre)} in m, body frame."""
    boxes = {}
    for foot, (width, height, left, row) in _common_cells(reaches, stance).items():
        widest = widest_boxes(reaches[foot], (left, row), (left + width - 1, row + height - 1))
        best = max(widest, key=lambda h: h * widest[h][0])
        boxes[foot] = _in_metres(reaches[foot], widest[best][0], best, *widest[best][1:])
    return boxes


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
