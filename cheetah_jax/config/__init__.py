"""Typed configs, the ground floor of the package: it imports nothing else of ours.

:mod:`~cheetah_jax.config.loading` is the TOML engine and :class:`ConfigError`; :mod:`~cheetah_jax.config.plan`
the plan schema; :mod:`~cheetah_jax.config.solvers` the ``[solver.<name>]`` option tables;
:mod:`~cheetah_jax.config.schedule` contact schedules written as letters.
"""

from cheetah_jax.config.loading import (
    ConfigError,
    apply_overrides,
    config_to_dict,
    load_flat_config,
    load_section,
    load_toml,
    require_positive,
)
from cheetah_jax.config.plan import (
    SOLVER_NAMES,
    CostConfig,
    GridConfig,
    PlanConfig,
    ProgramConfig,
    RobotConfig,
    SolverConfig,
    TaskConfig,
    TerrainConfig,
    load_plan_config,
    plan_config_from_dict,
)
from cheetah_jax.config.schedule import parse_sequence, sequence_label
from cheetah_jax.config.solvers import (
    BonminOptions,
    EnumerateOptions,
    FixedScheduleOptions,
    IpoptOptions,
    RelaxedOptions,
    ScipOptions,
)

__all__ = [
    "SOLVER_NAMES", "BonminOptions", "ConfigError", "CostConfig", "EnumerateOptions", "FixedScheduleOptions",
    "GridConfig", "IpoptOptions", "PlanConfig", "ProgramConfig", "RelaxedOptions", "RobotConfig", "ScipOptions",
    "SolverConfig", "TaskConfig", "TerrainConfig", "apply_overrides", "config_to_dict", "load_flat_config",
    "load_plan_config", "load_section", "load_toml", "parse_sequence", "plan_config_from_dict", "require_positive",
    "sequence_label",
]
