"""Typed experiment configs: TOML files -> frozen dataclasses, validated with one clear line per error.

A config file has one table per section (``[robot]``, ``[terrain]``, ``[task]``, ``[grid]``, ``[cost]``,
``[solver]``). :func:`load_section` turns a mapping into a dataclass, rejecting unknown keys, wrong types and
values the dataclass's ``validate`` finds impossible, always naming the offending key. ``--set
section.key=value`` overrides are applied to the raw mapping before validation, so they get the same checks.
Robot values left out are derived from the Brax half-cheetah MJCF when the config is resolved
(:func:`resolve_plan_config`), so that a resolved config holds every number the program needs.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Literal, Mapping

from cheetah_jax.solver_options import (
    BonminOptions,
    EnumerateOptions,
    FixedScheduleOptions,
    IpoptOptions,
    RelaxedOptions,
    ScipOptions,
)


class ConfigError(ValueError):
    """A config problem, stated in one line that names the key and says how to fix it."""


# --------------------------------------------------------------------------------------------------- sections
@dataclasses.dataclass(frozen=True)
class RobotConfig:
    """Single-rigid-body robot; every ``None`` is derived from the MJCF (see :mod:`cheetah_jax.robot`)."""

    mjcf: str | None = None  # path to the MJCF; None = brax's half_cheetah.xml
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
    box_size: tuple[float, float] | None = None  # kinematic box (width, height) (m)
    stance_depth: float = 0.85  # box centre below the hip, as a fraction of the leg reach
    box_fraction: tuple[float, float] = (0.45, 0.2)  # box (width, height) as fractions of the leg reach
    max_force_body_weights: float = 2.0  # bound on each component of a foot's force, in body weights
    max_foot_speed: float = 5.0  # m/s, bound on each foot velocity component (the seed's value)
    max_body_speed: float = 4.0  # m/s, bound on |vx| and |vy| of the body
    max_pitch: float = 0.8  # rad, bound on |theta - terrain angle|
    max_pitch_rate: float = 8.0  # rad/s

    def validate(self) -> None:
        for name in ("mass", "pitch_inertia", "gravity", "leg_reach_front", "leg_reach_hind"):
            _positive(self, name, allow_none=True)
        if self.friction is not None and self.friction < 0:
            raise ConfigError(f"robot.friction = {self.friction} is negative: use a coefficient >= 0")
        if self.box_size is not None and min(self.box_size) <= 0:
            raise ConfigError(f"robot.box_size = {list(self.box_size)} must have both sides > 0")
        if not 0 < self.stance_depth < 1:
            raise ConfigError(f"robot.stance_depth = {self.stance_depth} must lie in (0, 1) (a fraction of the leg reach)")
        if min(self.box_fraction) <= 0:
            raise ConfigError(f"robot.box_fraction = {list(self.box_fraction)} must have both fractions > 0")
        for name in ("max_force_body_weights", "max_foot_speed", "max_body_speed", "max_pitch", "max_pitch_rate"):
            _positive(self, name)
        if self.mjcf is not None and not Path(self.mjcf).is_file():
            raise ConfigError(f"robot.mjcf = '{self.mjcf}': no such file; give a path to an MJCF or leave it out")


@dataclasses.dataclass(frozen=True)
class TerrainConfig:
    kind: Literal["flat", "slope"] = "flat"
    angle_deg: float = 0.0  # slope angle, positive = uphill in +x

    def validate(self) -> None:
        if self.kind == "flat" and self.angle_deg != 0.0:
            raise ConfigError("terrain.angle_deg is set but terrain.kind = 'flat': use kind = 'slope'")
        if abs(self.angle_deg) >= 30.0:
            raise ConfigError(f"terrain.angle_deg = {self.angle_deg}: slopes of 30 degrees or more are out of range")


@dataclasses.dataclass(frozen=True)
class TaskConfig:
    kind: Literal["stand", "translate", "periodic"] = "translate"
    distance: float = 0.5  # m, translate
    duration: float = 1.0  # s
    speed: float = 1.0  # m/s, periodic average forward speed

    def validate(self) -> None:
        _positive(self, "duration")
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
class SolverConfig:
    name: str = "relaxed"
    time_limit: float = 60.0  # s
    gap_limit: float = 1e-4  # relative gap at which exact solvers stop
    node_limit: int = -1  # branch-and-bound nodes, -1 = no limit
    seed: int = 0
    threads: int = 1
    scip: ScipOptions = ScipOptions()
    bonmin: BonminOptions = BonminOptions()
    enumerate: EnumerateOptions = EnumerateOptions()
    relaxed: RelaxedOptions = RelaxedOptions()
    ipopt: IpoptOptions = IpoptOptions()
    fixed_schedule: FixedScheduleOptions = FixedScheduleOptions()

    def validate(self) -> None:
        from cheetah_jax.solvers import SOLVERS

        if self.name not in SOLVERS:
            raise ConfigError(f"solver.name = '{self.name}' is unknown: choose one of {sorted(SOLVERS)}")
        _positive(self, "time_limit")
        _positive(self, "gap_limit", allow_zero=True)
        _positive(self, "threads")


@dataclasses.dataclass(frozen=True)
class PlanConfig:
    robot: RobotConfig = RobotConfig()
    terrain: TerrainConfig = TerrainConfig()
    task: TaskConfig = TaskConfig()
    grid: GridConfig = GridConfig()
    cost: CostConfig = CostConfig()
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
        speed = {"stand": 0.0, "translate": task.distance / task.duration, "periodic": abs(task.speed)}[task.kind]
        if speed > self.robot.max_body_speed:
            raise ConfigError(
                f"task asks for an average speed of {speed:g} m/s, beyond robot.max_body_speed = "
                f"{self.robot.max_body_speed:g} m/s: shorten task.distance/task.speed or lengthen task.duration")


# --------------------------------------------------------------------------------------------------- loading
def load_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file '{path}' does not exist: pass a path to a TOML file (see configs/)")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file '{path}' is not valid TOML: {exc}") from None


def load_flat_config(path: str | Path, keys: Mapping[str, type]) -> dict[str, Any]:
    """A benchmark's flat TOML config: exactly ``keys``, each of its type (an integer is accepted as a float)."""
    data = load_toml(path)
    unknown, missing = sorted(set(data) - set(keys)), sorted(set(keys) - set(data))
    if unknown:
        raise ConfigError(f"{path}: unknown key '{unknown[0]}', known keys are {sorted(keys)}")
    if missing:
        raise ConfigError(f"{path}: missing key '{missing[0]}'")
    for key, kind in keys.items():
        if kind is float and isinstance(data[key], int) and not isinstance(data[key], bool):
            data[key] = float(data[key])
        if not isinstance(data[key], kind):
            raise ConfigError(f"{path}: '{key}' must be a {kind.__name__}")
    return data


def apply_overrides(data: Mapping[str, Any], overrides: typing.Iterable[str]) -> dict[str, Any]:
    """Apply ``section.key=value`` overrides (values parsed as TOML, else taken as strings) to a nested mapping."""
    result = _deep_copy(data)
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set '{item}' is not of the form section.key=value")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        *parents, leaf = key.strip().split(".")
        node = result
        for part in parents:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"--set '{item}': '{part}' is a value, not a section")
            node = child
        node[leaf] = value
    return result


def load_section(cls: type, data: Any, where: str) -> Any:
    """Build the dataclass ``cls`` from a mapping, checking keys and types; ``where`` names it in errors."""
    if isinstance(data, cls):
        return data
    if not isinstance(data, Mapping):
        raise ConfigError(f"[{where}] must be a table of keys, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"unknown key '{_join(where, unknown[0])}': known keys of [{where}] are {sorted(fields)}")
    values = {name: _coerce(hints[name], data[name], _join(where, name)) for name in fields if name in data}
    obj = cls(**values)
    if hasattr(obj, "validate"):
        obj.validate()
    return obj


def load_plan_config(path: str | Path, overrides: typing.Iterable[str] = ()) -> PlanConfig:
    """Read, override and validate a plan config; robot values stay unresolved (see :func:`resolve_plan_config`)."""
    return plan_config_from_dict(apply_overrides(load_toml(path), overrides))


def plan_config_from_dict(data: Mapping[str, Any]) -> PlanConfig:
    return load_section(PlanConfig, data, "config")


def resolve_plan_config(cfg: PlanConfig) -> PlanConfig:
    """Fill every derived robot value from the MJCF, and re-check the result."""
    from cheetah_jax.robot import resolve_robot

    resolved = dataclasses.replace(cfg, robot=resolve_robot(cfg.robot))
    resolved.robot.validate()
    from cheetah_jax.robot import check_box_reachable

    check_box_reachable(resolved.robot)
    return resolved


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """A plain nested dict (tuples as lists, ``None`` values dropped) that TOML and JSON can hold."""
    out: dict[str, Any] = {}
    for field in dataclasses.fields(cfg):
        value = getattr(cfg, field.name)
        if value is None:
            continue
        if dataclasses.is_dataclass(value):
            value = config_to_dict(value)
        elif isinstance(value, tuple):
            value = [config_to_dict(v) if dataclasses.is_dataclass(v) else v for v in value]
        out[field.name] = value
    return out


# --------------------------------------------------------------------------------------------------- helpers
def _join(where: str, key: str) -> str:
    return key if where == "config" else f"{where}.{key}"


def _deep_copy(data: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, Mapping) else v for k, v in data.items()}


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _coerce(tp: Any, value: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        errors = []
        for option in options:
            try:
                return _coerce(option, value, key)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0])
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{key} = {value!r} is not allowed: choose one of {list(args)}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key} must be a list, got {type(value).__name__} {value!r}")
        items = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
        if len(items) != len(value):
            raise ConfigError(f"{key} must be a list of {len(items)} values, got {len(value)}")
        return tuple(_coerce(t, v, f"{key}[{i}]") for i, (t, v) in enumerate(zip(items, value)))
    if dataclasses.is_dataclass(tp):
        return load_section(tp, value, key)
    if tp is dict or origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key} must be a table, got {type(value).__name__} {value!r}")
        return _deep_copy(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} must be a number, got {type(value).__name__} {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{key} = {value} is not finite")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} must be an integer, got {type(value).__name__} {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {type(value).__name__} {value!r}")
        return value
    raise ConfigError(f"{key}: unsupported type {_type_name(tp)}")


def _positive(obj: Any, name: str, allow_none: bool = False, allow_zero: bool = False) -> None:
    value = getattr(obj, name)
    if value is None and allow_none:
        return
    section = {RobotConfig: "robot", SolverConfig: "solver"}.get(type(obj), type(obj).__name__)
    if value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{section}.{name} = {value} is impossible: it must be {bound}")
