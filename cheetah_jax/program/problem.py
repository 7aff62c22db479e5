"""The numbers of one planning problem, resolved from a config, as a JAX pytree.

Numeric fields are pytree leaves, so a jitted solve can be vmapped over tasks and differentiated with respect
to task parameters (distance, speed, duration) and robot parameters (mass, inertia). Structural fields (grid
sizes, scheme, contact resolution, terrain, task kind) are static.

Derived bounds are *physical*: the force big-M is ``max_force_body_weights x m g`` per component, the foot
velocity big-M the foot speed bound, and the foot height big-M the highest a foot can be (the body's ballistic
apex at ``max_body_speed`` above the nominal height, plus the farthest box corner from the CoM, plus the slope's
rise over that reach, plus the height span of foothold regions).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax
import numpy as np

from cheetah_jax.config import PlanConfig
from cheetah_jax.robot import FEET, resolve_plan_config
from cheetah_jax.terrain import Terrain, terrain_from_config


@dataclasses.dataclass(frozen=True)
class Problem:
    # ---- static structure
    n_phases: int
    knots_per_phase: int
    contact_per: Literal["phase", "knot"]
    scheme: Literal["euler", "trapezoidal"]
    task_kind: Literal["stand", "translate", "periodic"]
    terrain: Terrain
    stance: Literal["velocity", "position"]  # how a stance foot is held still (program.constraints)
    swing_clearance: float  # m at a swing phase's middle knot; 0 = no rows (static: it decides whether rows exist)
    # ---- robot (leaves)
    mass: float
    pitch_inertia: float
    gravity: float
    friction: float
    hip: np.ndarray  # (2 feet, 2) body frame from the CoM
    foot_center: np.ndarray  # (2 feet, 2) body frame from the CoM
    box_half: np.ndarray  # (2 feet, 2) half width, half height of each foot's kinematic box
    max_force_body_weights: float
    max_foot_speed: float
    max_body_speed: float
    max_pitch: float
    max_pitch_rate: float
    # ---- task and grid (leaves)
    duration: float
    distance: float
    speed: float
    min_phase_duration: float
    max_phase_duration: float
    # ---- cost weights (leaves)
    w_force: float
    w_foot_velocity: float
    w_pitch: float
    w_pitch_rate: float
    w_vertical_velocity: float

    # ---------------------------------------------------------------- sizes
    @property
    def n_intervals(self) -> int:
        return self.n_phases * self.knots_per_phase

    @property
    def n_knots(self) -> int:
        return self.n_intervals + 1

    @property
    def phase_of_interval(self) -> np.ndarray:
        return np.arange(self.n_intervals) // self.knots_per_phase

    @property
    def phase_of_knot(self) -> np.ndarray:
        return np.minimum(np.arange(self.n_knots) // self.knots_per_phase, self.n_phases - 1)

    @property
    def n_regions(self) -> int:
        """Foothold regions of the terrain (0 unless it is :class:`~cheetah_jax.terrain.Regions`)."""
        return len(getattr(self.terrain, "regions", ()))

    @property
    def middle_knots(self) -> np.ndarray:
        """The middle knot p K + K // 2 of every phase p."""
        return np.arange(self.n_phases) * self.knots_per_phase + self.knots_per_phase // 2

    @property
    def contact_shape(self) -> tuple[int, int]:
        return (self.n_phases, 2) if self.contact_per == "phase" else (self.n_knots, 2)

    @property
    def structure(self) -> tuple:
        """The static fields: what a compiled program depends on besides the numbers (which are traced leaves;
        a slope's angle is one, :attr:`~cheetah_jax.terrain.Terrain.structure`)."""
        return tuple(self.terrain.structure if name == "terrain" else getattr(self, name) for name in _STATIC)

    # ---------------------------------------------------------------- derived physics
    @property
    def body_weight(self):
        return self.mass * self.gravity

    @property
    def big_m_force(self):
        return self.max_force_body_weights * self.body_weight

    @property
    def big_m_velocity(self):
        return self.max_foot_speed

    @property
    def nominal_height(self):
        """CoM height above the ground with both feet at their box centres and the body level."""
        return -0.5 * (self.foot_center[0, 1] + self.foot_center[1, 1])

    @property
    def max_body_height(self):
        """Nominal height plus the ballistic apex of a take-off at ``max_body_speed``."""
        return self.nominal_height + self.max_body_speed ** 2 / (2 * self.gravity)

    @property
    def max_leg_extent(self):
        """Largest distance from the CoM to any point of either kinematic box."""
        corners = abs(self.foot_center) + self.box_half
        return ((corners ** 2).sum(axis=-1) ** 0.5).max()

    @property
    def big_m_height(self):
        return (self.max_body_height + self.max_leg_extent * (1.0 + abs(self.terrain.grade))
                + self.terrain.height_span)

    @property
    def foot_x_range(self):
        """Where a foot can be: the body's x range (the task's travel widened by the leg extent) plus the extent."""
        return -2.0 * self.max_leg_extent, self.travel + 2.0 * self.max_leg_extent

    @property
    def nominal_step(self):
        return self.duration / self.n_intervals

    @property
    def travel(self):
        """Forward distance covered by the task."""
        return {"stand": 0.0 * self.distance, "translate": self.distance,
                "periodic": self.speed * self.duration}[self.task_kind]

    # ---------------------------------------------------------------- construction
    @classmethod
    def from_config(cls, cfg: PlanConfig) -> "Problem":
        if cfg.robot.mass is None:
            cfg = resolve_plan_config(cfg)
        robot, grid, task, cost = cfg.robot, cfg.grid, cfg.task, cfg.cost
        return cls(
            n_phases=grid.phases, knots_per_phase=grid.knots_per_phase, contact_per=grid.contact_per,
            scheme=grid.scheme, task_kind=task.kind, terrain=terrain_from_config(cfg.terrain),
            stance=cfg.program.stance, swing_clearance=cfg.program.swing_clearance,
            mass=robot.mass, pitch_inertia=robot.pitch_inertia, gravity=robot.gravity, friction=robot.friction,
            hip=np.array([robot.hip_front, robot.hip_hind]),
            foot_center=np.array([robot.foot_center_front, robot.foot_center_hind]),
            box_half=np.asarray([robot.box_size_of(foot) for foot in FEET]) / 2,
            max_force_body_weights=robot.max_force_body_weights, max_foot_speed=robot.max_foot_speed,
            max_body_speed=robot.max_body_speed, max_pitch=robot.max_pitch, max_pitch_rate=robot.max_pitch_rate,
            duration=task.duration, distance=task.distance if task.kind == "translate" else 0.0,
            speed=task.speed if task.kind == "periodic" else 0.0,
            min_phase_duration=grid.min_phase_duration, max_phase_duration=grid.max_phase_duration,
            w_force=cost.force, w_foot_velocity=cost.foot_velocity, w_pitch=cost.pitch,
            w_pitch_rate=cost.pitch_rate, w_vertical_velocity=cost.vertical_velocity,
        )


_STATIC = ("n_phases", "knots_per_phase", "contact_per", "scheme", "task_kind", "terrain", "stance", "swing_clearance")
_META = [name for name in _STATIC if name != "terrain"]  # the terrain is a pytree: its static part is in its treedef
jax.tree_util.register_dataclass(
    Problem,
    data_fields=[f.name for f in dataclasses.fields(Problem) if f.name not in _META],
    meta_fields=_META,
)


def rest_state(problem: Problem, x, xp):
    """Body at rest at horizontal position x: nominal height above the terrain, level with it."""
    zero = 0.0 * x
    return xp.stack([x, problem.terrain.height(x, xp) + problem.nominal_height, zero + problem.terrain.angle,
                     zero, zero, zero])
