"""Plan files: a solved trajectory with the resolved config it was solved with, as JSON ("cheetah-plan/1").

A plan file holds everything needed to check it: the fully resolved config (every robot number included),
the knot times, phase durations, body and foot trajectories and per-knot contacts. :func:`load_plan` rebuilds
the same :class:`~cheetah_jax.program.Variables`; per-phase contacts are read back from each phase's first knot.
The ``solver`` object is the :class:`~cheetah_jax.solvers.output.SolverReport` of the solve.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from cheetah_jax.config import ConfigError, PlanConfig, config_to_dict, plan_config_from_dict
from cheetah_jax.io import atomic_write_text
from cheetah_jax.program import BODY_STATES, FEET, Problem, Variables, contact_per_knot
from cheetah_jax.solvers.output import SolverReport

FORMAT = "cheetah-plan/1"


@dataclasses.dataclass
class Plan:
    config: dict[str, Any]
    variables: Variables | None
    status: str
    objective: float | None
    solver: SolverReport
    # As stored in the file, so the verifier can check them against what the variables imply:
    stored_knot_contact: np.ndarray | None = dataclasses.field(default=None, repr=False)
    stored_times: np.ndarray | None = dataclasses.field(default=None, repr=False)

    def plan_config(self) -> PlanConfig:
        return plan_config_from_dict(upgrade_config(self.config))

    def problem(self) -> Problem:
        return Problem.from_config(self.plan_config())

    def knot_times(self) -> np.ndarray:
        return knot_times(self.problem(), np.asarray(self.variables.durations))

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"format": FORMAT, "config": self.config, "status": self.status,
                               "objective": self.objective, "solver": self.solver.to_dict()}
        if self.variables is None:
            return out
        problem = self.problem()
        v = Variables(*(np.asarray(part, dtype=float) for part in self.variables))
        contact = contact_per_knot(problem, v.contact)
        out["t"] = knot_times(problem, v.durations).tolist()
        out["phase_durations"] = v.durations.tolist()
        out["body"] = {key: v.body[:, i].tolist() for i, key in enumerate(BODY_STATES)}
        for i, foot in enumerate(FEET):
            out[foot] = {"px": v.foot_pos[:, i, 0].tolist(), "py": v.foot_pos[:, i, 1].tolist(),
                         "fx": v.force[:, i, 0].tolist(), "fy": v.force[:, i, 1].tolist(),
                         "contact": contact[:, i].tolist()}
            if problem.stance == "velocity":  # the position form has no foot velocities
                out[foot] |= {"vx": v.foot_vel[:, i, 0].tolist(), "vy": v.foot_vel[:, i, 1].tolist()}
            if problem.n_regions:  # foothold region bits of every knot
                out[foot]["region"] = contact_per_knot(problem, v.region)[:, i].tolist()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "plan") -> "Plan":
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: holds a JSON {type(data).__name__}, not a plan (an object with format "
                              f"'{FORMAT}')")
        if data.get("format") != FORMAT:
            raise ConfigError(f"{source}: format is {data.get('format')!r}, expected '{FORMAT}'")
        for key in ("config", "status", "solver"):
            if key not in data:
                raise ConfigError(f"{source}: missing key '{key}'")
        plan = cls(config=data["config"], variables=None, status=data["status"], objective=data.get("objective"),
                   solver=SolverReport.from_dict(data["solver"]))
        if "body" not in data:
            return plan
        problem = plan.problem()
        try:
            body = np.stack([np.asarray(data["body"][k], float) for k in BODY_STATES], axis=1)
            feet = [data[foot] for foot in FEET]
            foot_pos = np.stack([np.stack([f["px"], f["py"]], axis=-1) for f in feet], axis=1).astype(float)
            foot_vel = (np.stack([np.stack([f["vx"], f["vy"]], axis=-1) for f in feet], axis=1).astype(float)
                        if problem.stance == "velocity" else np.zeros((problem.n_knots, 2, 0)))
            force = np.stack([np.stack([f["fx"], f["fy"]], axis=-1) for f in feet], axis=1).astype(float)
            knot_contact = np.stack([np.asarray(f["contact"], float) for f in feet], axis=1)
            durations = np.asarray(data["phase_durations"], float)
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{source}: trajectory data is incomplete or malformed ({exc})") from None
        if body.shape[0] != problem.n_knots or durations.shape != (problem.n_phases,):
            raise ConfigError(f"{source}: has {body.shape[0]} knots and {durations.size} phases, but its config "
                              f"asks for {problem.n_knots} knots and {problem.n_phases} phases")
        try:
            knot_region = np.stack([np.asarray(f["region"], float).reshape(-1, problem.n_regions) if problem.n_regions
                                    else np.zeros((problem.n_knots, 0)) for f in feet], axis=1)
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{source}: foothold region bits are missing or malformed ({exc})") from None
        locations = np.arange(problem.n_phases) * problem.knots_per_phase if problem.contact_per == "phase" \
            else np.arange(problem.n_knots)
        plan.variables = Variables(body, foot_pos, foot_vel, force, knot_contact[locations], durations,
                                   knot_region[locations])
        plan.stored_knot_contact = knot_contact
        plan.stored_times = np.asarray(data["t"], float) if "t" in data else None
        return plan


def upgrade_config(config: dict[str, Any]) -> dict[str, Any]:
    """Read configs written by earlier revisions of the same format.

    ``solver.scip.objective_bound`` was a boolean until the impulse bound could be reported without being imposed:
    false meant no bound ("off"), true imposed it inside SCIP ("impose"). ``solver.threads`` was read by no solver
    and is gone, so it is dropped.
    """
    if "threads" in config.get("solver", {}):
        config = {**config, "solver": {key: value for key, value in config["solver"].items() if key != "threads"}}
    scip = config.get("solver", {}).get("scip", {})
    if isinstance(scip.get("objective_bound"), bool):
        config = {**config, "solver": {**config["solver"], "scip": {
            **scip, "objective_bound": "impose" if scip["objective_bound"] else "off"}}}
    return config


def knot_times(problem: Problem, durations: np.ndarray) -> np.ndarray:
    steps = np.asarray(durations)[problem.phase_of_interval] / problem.knots_per_phase
    return np.concatenate([[0.0], np.cumsum(steps)])


def make_plan(cfg: PlanConfig, variables: Variables | None, status: str, objective: float | None,
              solver: SolverReport) -> Plan:
    return Plan(config=config_to_dict(cfg), variables=variables, status=status, objective=objective, solver=solver)


def save_plan(path: str | Path, plan: Plan) -> Path:
    return atomic_write_text(path, json.dumps(plan.to_dict(), indent=1) + "\n")


def load_plan(path: str | Path) -> Plan:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"plan file '{path}' does not exist: pass the plan.json written by `cheetah-jax plan`")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"plan file '{path}' is not valid JSON: {exc}") from None
    return Plan.from_dict(data, source=str(path))
