"""Configs: every committed config loads; bad input gets one line naming the key and exit code 2."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from cheetah_jax.cli import main as cli_main
from cheetah_jax.config import (
    ConfigError,
    apply_overrides,
    config_to_dict,
    load_plan_config,
    plan_config_from_dict,
)
from cheetah_jax.robot import resolve_plan_config
from conftest import CONFIGS

PLAN_CONFIGS = ["stand", "translate", "periodic", "tiny"]


@pytest.mark.parametrize("name", PLAN_CONFIGS)
def test_committed_plan_configs_load_and_resolve(name):
    cfg = resolve_plan_config(load_plan_config(CONFIGS / f"{name}.toml"))
    assert cfg.robot.mass == pytest.approx(14.0)
    assert plan_config_from_dict(config_to_dict(cfg)) == cfg


def test_robot_defaults_come_from_the_mjcf():
    robot = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml")).robot
    assert robot.pitch_inertia == pytest.approx(3.32, abs=0.01)
    assert robot.com_offset == pytest.approx((0.038, -0.149), abs=1e-3)
    assert robot.friction == pytest.approx(0.4)
    assert robot.hip_front[0] - robot.hip_hind[0] == pytest.approx(1.0)
    overridden = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml", ["robot.mass=20.0"])).robot
    assert overridden.mass == 20.0 and overridden.pitch_inertia == robot.pitch_inertia


BAD_INPUT = [
    (["grid.phase=3"], "unknown key 'grid.phase'"),
    (["grid.phases=0"], "grid.phases"),
    (["grid.phases=2.5"], "grid.phases must be an integer"),
    (["robot.mass=-3.0"], "robot.mass"),
    (["grid.scheme='rk4'"], "grid.scheme"),
    (["task.distance=50.0"], "beyond robot.max_body_speed"),
    (["robot.box_size=[0.6, 0.6]"], "robot.box_size"),
    (["task.duration=0.05"], "task.duration"),
    (["solver.name='gurobi'"], "solver.name"),
    (["nosection.key=1"], "unknown key 'nosection'"),
]


@pytest.mark.parametrize("overrides,message", BAD_INPUT, ids=[b[1] for b in BAD_INPUT])
def test_bad_values_are_named(overrides, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[")):
        resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml", overrides))


@pytest.mark.parametrize("overrides,message", BAD_INPUT[:4], ids=[b[1] for b in BAD_INPUT[:4]])
def test_the_command_line_prints_one_line_and_exits_2(overrides, message, capsys):
    argv = ["plan", str(CONFIGS / "tiny.toml")] + [a for o in overrides for a in ("--set", o)]
    assert cli_main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and message in err and "\n" not in err


def test_missing_files_are_reported(tmp_path, capsys):
    assert cli_main(["plan", str(tmp_path / "nope.toml")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert cli_main(["verify", str(tmp_path / "nope.json")]) == 2
    assert "does not exist" in capsys.readouterr().err
    broken = tmp_path / "broken.toml"
    broken.write_text("[grid\nphases = 2")
    assert cli_main(["plan", str(broken)]) == 2
    assert "not valid TOML" in capsys.readouterr().err


def test_overrides_parse_values_as_toml():
    data = apply_overrides({"grid": {"phases": 2}}, ["grid.phases=5", "solver.name=scip", "robot.box_size=[0.2, 0.1]"])
    assert data == {"grid": {"phases": 5}, "solver": {"name": "scip"}, "robot": {"box_size": [0.2, 0.1]}}
    with pytest.raises(ConfigError, match="section.key=value"):
        apply_overrides({}, ["phases"])


def test_help_lists_every_verb_of_the_mission():
    out = subprocess.run([sys.executable, "-m", "cheetah_jax.cli", "--help"], capture_output=True, text=True).stdout
    for verb in ("plan", "verify", "run", "compare", "demos", "train", "evaluate"):
        assert verb in out
    assert "``" not in out and "module" not in out  # written for users, not the package's docstring
    assert "cheetah-jax plan configs/translate.toml" in out and "VERB --help" in out


def test_the_config_names_exactly_the_registered_solvers():
    from cheetah_jax.config import SOLVER_NAMES
    from cheetah_jax.solvers.run import SOLVERS

    assert set(SOLVER_NAMES) == set(SOLVERS)


def test_the_robot_numbers_come_from_the_chosen_environments_model():
    from cheetah_jax.robot import model_xml

    assert "gymnasium" in str(model_xml("halfcheetah_v5")) and "brax" in str(model_xml("halfcheetah"))
    stock = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml")).robot
    v5 = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml", ["robot.model='halfcheetah_v5'"])).robot
    assert v5.model == "halfcheetah_v5"
    for name in ("mass", "pitch_inertia", "hip_front", "leg_reach_hind", "box_size"):  # same bodies, same numbers
        assert getattr(v5, name) == pytest.approx(getattr(stock, name)), name


def _legs_and_gears():
    """The leg chains of `kinematics` (an FK of their own) with the MJCF's gears in action order."""
    import mujoco

    from cheetah_jax.brax_bridge import kinematics as kin
    from cheetah_jax.robot import brax_half_cheetah_xml

    model = kin.load_model()
    gear = mujoco.MjModel.from_xml_path(str(brax_half_cheetah_xml())).actuator_gear[:, 0]
    return model, {"hind": (model.leg("back"), gear[:3], model.damping[:3]),
                   "front": (model.leg("front"), gear[3:], model.damping[3:])}


def test_the_kinematic_box_lies_in_each_foot_sweep_and_the_sweep_holds_every_reachable_foot_position():
    from cheetah_jax.brax_bridge import kinematics as kin

    robot = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml")).robot
    model, legs = _legs_and_gears()
    rng = np.random.default_rng(0)
    half = np.asarray(robot.box_size) / 2
    for foot, (leg, _, _) in legs.items():
        corners = np.stack(np.meshgrid(*[(lo, hi) for lo, hi in zip(leg.lower, leg.upper)]), -1).reshape(-1, 3)
        q = np.concatenate([rng.uniform(leg.lower, leg.upper, (4000, 3)), corners])  # extremes lie near corners
        contact = kin.foot_tip(leg, q) - np.array([0.0, model.foot_radius]) - np.asarray(robot.com_offset)
        sweep = np.asarray(getattr(robot, f"sweep_{foot}"))
        assert np.all(contact >= sweep[:2] - 1e-6) and np.all(contact <= sweep[2:] + 1e-6), foot
        assert np.all(contact.min(axis=0) < sweep[:2] + 0.02) and np.all(contact.max(axis=0) > sweep[2:] - 0.02)
        center = np.asarray(getattr(robot, f"foot_center_{foot}"))
        assert np.all(center - half >= sweep[:2] - 1e-9) and np.all(center + half <= sweep[2:] + 1e-9), foot
    gaps = [np.minimum(np.asarray(getattr(robot, f"foot_center_{f}")) - half - np.asarray(getattr(robot, f"sweep_{f}"))[:2],
                       np.asarray(getattr(robot, f"sweep_{f}"))[2:] - np.asarray(getattr(robot, f"foot_center_{f}")) - half)
            for f in legs]
    assert np.min(gaps, axis=0) == pytest.approx([0.0, 0.0], abs=1e-9)  # the largest box: it touches a sweep per axis
    assert robot.box_size[0] > 0.8 and robot.box_size[1] > 0.3  # the old default, 0.45 x 0.2 leg reaches, was 0.28 x 0.12


def test_force_and_speed_bounds_follow_from_the_gears_through_the_leg_jacobian():
    from cheetah_jax.brax_bridge import kinematics as kin

    robot = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml")).robot
    _, legs = _legs_and_gears()
    capacity, sweep = [], []
    for leg, gear, damping in legs.values():
        jac = kin.tip_jacobian(leg, np.zeros(3))  # the contact point sits a fixed radius below the tip
        capacity.append(np.min(gear / np.abs(jac[1])))
        sweep.append(np.abs(jac[0]) @ (gear / damping))
        binding = np.argmin(gear / np.abs(jac[1]))  # at the bound that joint's torque is its actuator's limit
        assert abs(jac[1, binding]) * capacity[-1] == pytest.approx(gear[binding])
    assert robot.max_force_body_weights * robot.mass * robot.gravity == pytest.approx(max(capacity), rel=1e-4)
    assert robot.max_body_speed == pytest.approx(max(sweep), rel=1e-4)
    assert robot.max_foot_speed == pytest.approx(2 * max(sweep), rel=1e-4)
    assert 2.0 < robot.max_force_body_weights < 4.0 and 8.0 < robot.max_body_speed < 30.0
    user = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml", ["robot.max_body_speed=4.0"])).robot
    assert user.max_body_speed == 4.0  # a value set in the config is kept
