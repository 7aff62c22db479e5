"""The plan config: one table per section (``[robot]``, ``[terrain]``, ``[task]``, ``[grid]``, ``[cost]``,
``[solver]`` with its ``[solver.<name>]`` option tables), each a frozen dataclass that validates itself.

Robot values left out (``None``) are derived from the MJCF when the config is resolved
(:func:`cheetah_jax.robot.resolve_plan_config`), so that a resolved config holds every number the program needs.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any, Literal, Mapping

from cheetah_jax.config.loading import ConfigError, apply_overrides, load_section, load_toml, require_positive
from cheetah_jax.config.solvers import (
    BonminOptions,
    EnumerateOptions,
    FixedScheduleOptions,
    IpoptOptions,
    RelaxedOptions,
    ScipOptions,
)

#: Every solver a plan config can name; :data:`cheetah_jax.solvers.run.SOLVERS` registers exactly these.
SolverName = Literal["relaxed", "ipopt", "scip", "bonmin", "enumerate", "fixed_schedule"]
SOLVER_NAMES: tuple[str, ...] = typing.get_args(SolverName)


# --------------------------------------------------------------------------------------------------- sections
#: Upper ends of the physically sensible robot values (a bound far beyond them only ruins the big-M numerics).
ROBOT_LIMITS: dict[str, tuple[float, str]] = {
    "mass": (1e4, "kg"), "pitch_inertia": (1e4, "kg m^2"), "gravity": (100.0, "m/s^2"), "friction": (10.0, ""),
    "leg_reach_front": (10.0, "m"), "leg_reach_hind": (10.0, "m"), "max_force_body_weights": (100.0, "body weights"),
    "max_foot_speed": (100.0, "m/s"), "max_body_speed": (100.0, "m/s"), "max_pitch": (3.1416, "rad"),
    "max_pitch_rate": (1000.0, "rad/s"),
}


#: robot.limits = "mjcf": the body speed bound (m/s). Not the joints' no-load bound (gear / damping through the leg
#: Jacobian: 23.3 m/s, which ignores armature, springs and link inertia and made the foot-height big-M, the body's
#: ballistic apex at that speed, 28 m) but a modelling choice above the 6-8 m/s RL policies run in halfcheetah_v5.
MJCF_BODY_SPEED = 10.0
#: robot.limits = "seed": the planning tasks' bounds (body weights, m/s, m/s), the seed's values.
SEED_BOUNDS = {"max_force_body_weights": 2.0, "max_foot_speed": 5.0, "max_body_speed": 4.0}


@dataclasses.dataclass(frozen=True)
class RobotConfig:
    """Single-rigid-body robot; every ``None`` is derived from the MJCF (see :mod:`cheetah_jax.robot`)."""

    model: Literal["halfcheetah", "halfcheetah_v5"] = "halfcheetah"  # the RL environment whose MJCF gives the numbers
    mjcf: str | None = None  # path to another MJCF (overrides model)
    mass: float | None = None  # kg, total mass of the model
    pitch_inertia: float | None = None  # kg m^2, composite inertia about the CoM at q = 0
    gravity: float | None = None  # m/s^2
    friction: float | None = None  # Coulomb coefficient of the floor
    com_offset: tuple[float, float] | None = None  # CoM from torso origin, torso frame (m)
    hip_front: tuple[float, float] | None = None  # body frame, from the CoM (m)
    hip_hind: tuple[float, float] | None = None
    leg_reach_front: float | None = None  # hip to contact point, leg straight (m)
    leg_reach_hind: float | None = None
    foot_center_front: tuple[float, float] | None = None  # centre of the kinematic box, body frame (m)
    foot_center_hind: tuple[float, float] | None = None
    # Kinematic box (width, height) (m): box_size for both feet; box_size_front / box_size_hind, each foot's own,
    # override it for that foot (giving all three is refused: box_size would hold for neither foot)
    box_size: tuple[float, float] | None = None
    box_size_front: tuple[float, float] | None = None
    box_size_hind: tuple[float, float] | None = None
    # limits = "mjcf": each foot's box the widest this high (m) anywhere in its reachable set (the running box, for
    # fast gaits: the longest sweep of a stance foot; cheetah_jax.leg_limits.widest_box); None: the largest-area box
    box_height: float | None = None
    stance_depth: float = 0.85  # stance point below the hip, as a fraction of the leg reach
    # Where the derived box and bounds come from (cheetah_jax.robot): "seed", the planning tasks' robot (a box of
    # box_fraction x the shorter leg reach centred on the stance points, 2 body weights, the seed's 5 m/s foot
    # speed, 4 m/s body speed); "mjcf", the Brax-facing robot of the gaits and demonstrations (each foot's own
    # largest box inside its reachable set over the joint ranges, the actuators' force bound, 10 m/s body speed).
    limits: Literal["seed", "mjcf"] = "seed"
    box_fraction: tuple[float, float] = (0.45, 0.2)  # limits = "seed": box (width, height) in shorter leg reaches
    max_force_body_weights: float | None = None  # bound on each component of a foot's force, in body weights
    max_foot_speed: float | None = None  # m/s, bound on each foot velocity component
    max_body_speed: float | None = None  # m/s, bound on |vx| and |vy| of the body
    max_pitch: float = 0.8  # rad, bound on |theta - terrain angle|
    max_pitch_rate: float = 8.0  # rad/s

    @property
    def body_speed_bound(self) -> float:
        """``max_body_speed``, or its default for ``limits`` when it is not set."""
        if self.max_body_speed is not None:
            return self.max_body_speed
        return SEED_BOUNDS["max_body_speed"] if self.limits == "seed" else MJCF_BODY_SPEED

    def box_size_of(self, foot: str) -> tuple[float, float] | None:
        """The foot's kinematic box (width, height): its own ``box_size_<foot>``, else ``box_size``."""
        return getattr(self, f"box_size_{foot}") or self.box_size

    def box_key_of(self, foot: str) -> str:
        """The config key that sets the foot's box (for messages)."""
        return f"robot.box_size_{foot}" if getattr(self, f"box_size_{foot}") is not None else "robot.box_size"

    def validate(self) -> None:
        for name in ("mass", "pitch_inertia", "gravity", "leg_reach_front", "leg_reach_hind"):
            require_positive(getattr(self, name), f"robot.{name}", allow_none=True)
        if self.friction is not None and self.friction < 0:
            raise ConfigError(f"robot.friction = {self.friction} is negative: use a coefficient >= 0")
        for name in ("box_size", "box_size_front", "box_size_hind"):
            size = getattr(self, name)
            if size is not None and min(size) <= 0:
                raise ConfigError(f"robot.{name} = {list(size)} must have both sides > 0")
        if None not in (self.box_size, self.box_size_front, self.box_size_hind):
            raise ConfigError("robot.box_size is set but robot.box_size_front and robot.box_size_hind override it for "
                              "both feet: give box_size (both feet) or the per-foot sizes, not all three")
        if self.box_height is not None:
            require_positive(self.box_height, "robot.box_height")
            if self.limits != "mjcf":
                raise ConfigError("robot.box_height chooses a box inside the legs' reachable sets: it needs "
                                  "robot.limits = 'mjcf'")
            sized = [name for name in ("box_size", "box_size_front", "box_size_hind") if getattr(self, name)]
            if sized:
                raise ConfigError(f"robot.box_height and robot.{sized[0]} both size the kinematic box: give one")
        if not 0 < self.stance_depth < 1:
            raise ConfigError(f"robot.stance_depth = {self.stance_depth} must lie in (0, 1) (a fraction of the leg reach)")
        if min(self.box_fraction) <= 0:
            raise ConfigError(f"robot.box_fraction = {list(self.box_fraction)} must have both fractions > 0")
        for name in ("max_force_body_weights", "max_foot_speed", "max_body_speed"):
            require_positive(getattr(self, name), f"robot.{name}", allow_none=True)
        for name in ("max_pitch", "max_pitch_rate"):
            require_positive(getattr(self, name), f"robot.{name}")
        for name, (most, unit) in ROBOT_LIMITS.items():
            value = getattr(self, name)
            if value is not None and value > most:
                raise ConfigError(f"robot.{name} = {value:g} is beyond any half-cheetah: at most {most:g} {unit}")
        if self.mjcf is not None and not Path(self.mjcf).is_file():
            raise ConfigError(f"robot.mjcf = '{self.mjcf}': no such file; give a path to an MJCF or leave it out")


@dataclasses.dataclass(frozen=True)
class TerrainConfig:
    kind: Literal["flat", "slope", "regions"] = "flat"
    angle_deg: float = 0.0  # slope angle, positive = uphill in +x
    # foothold regions [x_start, x_end, height] (m), in order with a gap between neighbours (kind = "regions")
    regions: tuple[tuple[float, float, float], ...] = ()

    def validate(self) -> None:
        if self.kind != "slope" and self.angle_deg != 0.0:
            raise ConfigError(f"terrain.angle_deg is set but terrain.kind = '{self.kind}': use kind = 'slope'")
        if abs(self.angle_deg) >= 30.0:
            raise ConfigError(f"terrain.angle_deg = {self.angle_deg}: slopes of 30 degrees or more are out of range")
        if self.kind != "regions":
            if self.regions:
                raise ConfigError(f"terrain.regions is set but terrain.kind = '{self.kind}': use kind = 'regions'")
            return
        if not self.regions:
            raise ConfigError("terrain.kind = 'regions' needs terrain.regions = [[x_start, x_end, height], ...]")
        for i, (start, end, height) in enumerate(self.regions):
            if end <= start:
                raise ConfigError(f"terrain.regions[{i}] = {list(self.regions[i])} is empty: x_end must exceed "
                                  "x_start")
            if abs(height) > MAX_REGION_HEIGHT:
                raise ConfigError(f"terrain.regions[{i}] has height {height:g} m: heights lie within "
                                  f"+-{MAX_REGION_HEIGHT:g} m")
        for i, (before, after) in enumerate(zip(self.regions[:-1], self.regions[1:])):
            if after[0] <= before[1]:
                raise ConfigError(
                    f"terrain.regions[{i + 1}] starts at {after[0]:g} m, not after regions[{i}] ends "
                    f"({before[1]:g} m): give regions in order with a gap between neighbours (merge touching "
                    "regions of one height)")


#: Heights of foothold regions a half-cheetah can step between (about its leg reach).
MAX_REGION_HEIGHT = 0.5


@dataclasses.dataclass(frozen=True)
class TaskConfig:
    kind: Literal["stand", "translate", "periodic"] = "translate"
    distance: float = 0.5  # m, translate
    duration: float = 1.0  # s
    speed: float = 1.0  # m/s, periodic average forward speed

    def validate(self) -> None:
        require_positive(self.duration, "task.duration")
        if self.kind == "translate" and self.distance < 0:
            raise ConfigError(f"task.distance = {self.distance} is negative: plan forward motion (>= 0)")


@dataclasses.dataclass(frozen=True)
class GridConfig:
    phases: int = 4
    knots_per_phase: int = 10
    contact_per: Literal["phase", "knot"] = "phase"
    scheme: Literal["euler", "trapezoidal"] = "euler"
    min_phase_duration: float = 0.05  # s
    max_phase_duration: float = 1.0  # s

    @property
    def contact_schedules(self) -> int:
        """How many contact schedules the grid allows: 4 contact pairs per phase, or per knot."""
        return 4 ** (self.phases if self.contact_per == "phase" else self.phases * self.knots_per_phase + 1)

    def validate(self) -> None:
        if self.phases < 1:
            raise ConfigError(f"grid.phases = {self.phases}: need at least 1 phase")
        if self.knots_per_phase < 1:
            raise ConfigError(f"grid.knots_per_phase = {self.knots_per_phase}: need at least 1 knot per phase")
        if self.min_phase_duration < 0:
            raise ConfigError(f"grid.min_phase_duration = {self.min_phase_duration} is negative")
        if self.max_phase_duration <= self.min_phase_duration:
            raise ConfigError("grid.max_phase_duration must exceed grid.min_phase_duration")


@dataclasses.dataclass(frozen=True)
class CostConfig:
    """Weights of the quadratic cost; each multiplies a sum of squares integrated over time (see program.cost)."""

    force: float = 1.0  # (|F| / m g)^2 per foot
    foot_velocity: float = 0.01  # |foot velocity|^2 per foot
    pitch: float = 1.0  # (theta - terrain angle)^2
    pitch_rate: float = 0.1  # omega^2
    vertical_velocity: float = 0.1  # vy^2

    def validate(self) -> None:
        for field in dataclasses.fields(self):
            if getattr(self, field.name) < 0:
                raise ConfigError(f"cost.{field.name} = {getattr(self, field.name)} is negative: weights are >= 0")


@dataclasses.dataclass(frozen=True)
class ProgramConfig:
    """Choices of the program's formulation (see :mod:`cheetah_jax.program.constraints`)."""

    swing_clearance: float = 0.0  # m, least height above the terrain of a swinging foot at its phase's middle knot
    stance: Literal["velocity", "position"] = "velocity"  # how a stance foot is held still (see program.constraints)

    def validate(self) -> None:
        if not 0.0 <= self.swing_clearance <= MAX_SWING_CLEARANCE:
            raise ConfigError(f"program.swing_clearance = {self.swing_clearance:g} m: give a height in "
                              f"[0, {MAX_SWING_CLEARANCE:g}] m (0 switches the rows off)")


#: The highest swing clearance a half-cheetah leg can lift its foot by (about half its reach).
MAX_SWING_CLEARANCE = 0.3


@dataclasses.dataclass(frozen=True)
class SolverConfig:
    name: SolverName = "relaxed"
    time_limit: float = 60.0  # s
    gap_limit: float = 1e-4  # relative gap at which exact solvers stop
    node_limit: int = -1  # branch-and-bound nodes, -1 = no limit
    seed: int = 0
    scip: ScipOptions = ScipOptions()
    bonmin: BonminOptions = BonminOptions()
    enumerate: EnumerateOptions = EnumerateOptions()
    relaxed: RelaxedOptions = RelaxedOptions()
    ipopt: IpoptOptions = IpoptOptions()
    fixed_schedule: FixedScheduleOptions = FixedScheduleOptions()

    def validate(self) -> None:
        require_positive(self.time_limit, "solver.time_limit")
        require_positive(self.gap_limit, "solver.gap_limit", allow_zero=True)
        if self.gap_limit > 1e20:
            raise ConfigError(f"solver.gap_limit = {self.gap_limit:g} is beyond what the solvers accept (1e20): it is "
                              "a relative gap, 0.01 meaning 1 %")


@dataclasses.dataclass(frozen=True)
class PlanConfig:
    robot: RobotConfig = RobotConfig()
    terrain: TerrainConfig = TerrainConfig()
    task: TaskConfig = TaskConfig()
    grid: GridConfig = GridConfig()
    cost: CostConfig = CostConfig()
    program: ProgramConfig = ProgramConfig()
    solver: SolverConfig = SolverConfig()

    def validate(self) -> None:
        grid, task = self.grid, self.task
        if grid.phases * grid.min_phase_duration > task.duration + 1e-12:
            raise ConfigError(
                f"task.duration = {task.duration} s is shorter than grid.phases x grid.min_phase_duration = "
                f"{grid.phases * grid.min_phase_duration:g} s: lengthen the task or lower the minimum")
        if grid.phases * grid.max_phase_duration < task.duration - 1e-12:
            raise ConfigError(
                f"task.duration = {task.duration} s is longer than grid.phases x grid.max_phase_duration = "
                f"{grid.phases * grid.max_phase_duration:g} s: add phases or raise the maximum")
        if self.solver.name == "fixed_schedule":
            schedule = self.solver.fixed_schedule.schedule
            if grid.contact_per != "phase" or len(schedule) != grid.phases:
                raise ConfigError(
                    f"solver.fixed_schedule.schedule = '{schedule}' needs one letter per phase: give {grid.phases} "
                    "letters from D F H . with grid.contact_per = 'phase'")
        if self.solver.name == "enumerate":
            if grid.contact_per != "phase":
                raise ConfigError(
                    "solver 'enumerate' needs grid.contact_per = 'phase': with per-knot contact bits there are "
                    f"4^{grid.phases * grid.knots_per_phase + 1} sequences; use solver scip or bonmin")
            if grid.contact_schedules > self.solver.enumerate.max_sequences:
                raise ConfigError(
                    f"grid.phases = {grid.phases} gives {grid.contact_schedules} contact sequences, more than "
                    f"solver.enumerate.max_sequences = {self.solver.enumerate.max_sequences}: lower grid.phases or "
                    "raise the limit")
        speed = {"stand": 0.0, "translate": task.distance / task.duration, "periodic": abs(task.speed)}[task.kind]
        if speed > self.robot.body_speed_bound:
            raise ConfigError(
                f"task asks for an average speed of {speed:g} m/s, beyond robot.max_body_speed = "
                f"{self.robot.body_speed_bound:g} m/s: shorten task.distance/task.speed or lengthen task.duration")


def load_plan_config(path: str | Path, overrides: typing.Iterable[str] = ()) -> PlanConfig:
    """Read, override and validate a plan config; robot values stay unresolved (see :mod:`cheetah_jax.robot`)."""
    return plan_config_from_dict(apply_overrides(load_toml(path), overrides))


def plan_config_from_dict(data: Mapping[str, Any]) -> PlanConfig:
    return load_section(PlanConfig, data, "config")
