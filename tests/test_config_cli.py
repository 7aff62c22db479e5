"""Configs: every committed config loads; bad input gets one line naming the key and exit code 2."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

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
    (["robot.box_size=[0.2, 0.1]", "robot.box_size_front=[0.2, 0.1]", "robot.box_size_hind=[0.3, 0.1]"],
     "not all three"),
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


def test_a_verify_process_exits_with_its_code_and_all_of_its_output(tmp_path):
    """``plan`` and ``verify`` end their process without the interpreter's teardown (``cli.exit_now``): the exit
    code and every line must still come out, the JSON report whole."""
    plan = Path(__file__).parents[1] / "results" / "plans" / "translate" / "enumerate" / "plan.json"
    env = {**os.environ, "CHEETAH_JAX_SERVER": "off"}

    def verify(*args):
        return subprocess.run([sys.executable, "-m", "cheetah_jax.cli", "verify", *args], capture_output=True,
                              text=True, env=env)

    missing = verify(str(tmp_path / "nope.json"))
    assert missing.returncode == 2 and "does not exist" in missing.stderr and missing.stderr.count("\n") == 1
    report = verify(str(plan), "--json")
    assert report.returncode == 0 and json.loads(report.stdout)
    assert verify(str(plan), "--tol", "1e-12").returncode == 1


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
    from cheetah_jax.mjcf import model_xml

    assert "gymnasium" in str(model_xml("halfcheetah_v5")) and "brax" in str(model_xml("halfcheetah"))
    stock = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml")).robot
    v5 = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml", ["robot.model='halfcheetah_v5'"])).robot
    assert v5.model == "halfcheetah_v5"
    for name in ("mass", "pitch_inertia", "hip_front", "leg_reach_hind", "box_size"):  # same bodies, same numbers
        assert getattr(v5, name) == pytest.approx(getattr(stock, name)), name


MJCF_ROBOT = ["robot.limits='mjcf'", "robot.model='halfcheetah_v5'"]  # the Brax-facing robot (configs/gaits.toml)


def _legs_and_gears():
    """The leg chains of `kinematics` (an FK and IK of their own) with the MJCF's gears in action order."""
    import mujoco

    from cheetah_jax import kinematics as kin
    from cheetah_jax.mjcf import model_xml

    model = kin.load_model(str(model_xml("halfcheetah_v5")))
    gear = mujoco.MjModel.from_xml_path(str(model_xml("halfcheetah_v5"))).actuator_gear[:, 0]
    return model, {"hind": (model.leg("back"), gear[:3]), "front": (model.leg("front"), gear[3:])}


def test_the_planning_tasks_keep_the_seed_robot_limits():
    from cheetah_jax.program import Problem

    cfg = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml"))
    robot = cfg.robot
    assert robot.limits == "seed"
    assert (robot.max_force_body_weights, robot.max_foot_speed, robot.max_body_speed) == (2.0, 5.0, 4.0)
    assert robot.box_size == pytest.approx(min(robot.leg_reach_front, robot.leg_reach_hind) * np.array([0.45, 0.2]))
    # one box for both feet, as before the boxes were per foot: the same resolved config and the same numbers
    assert not {"box_size_front", "box_size_hind"} & set(config_to_dict(robot))
    assert np.array_equal(Problem.from_config(cfg).box_half, [np.asarray(robot.box_size) / 2] * 2)


def test_every_point_of_the_mjcf_box_is_reached_by_the_leg_within_its_joint_ranges():
    """The IK of the tracker (its own solver) places each foot at every point of its box, corners and edges
    included, with the joints inside their ranges: the box is inscribed in the reachable set, not its bounding box."""
    from cheetah_jax import kinematics as kin

    robot = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml", MJCF_ROBOT)).robot
    model, legs = _legs_and_gears()
    seed = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml")).robot
    unit = np.stack(np.meshgrid(np.linspace(-1, 1, 9), np.linspace(-1, 1, 9)), -1).reshape(-1, 2)
    for foot, (leg, _) in legs.items():
        size = np.asarray(robot.box_size_of(foot))
        center = np.asarray(getattr(robot, f"foot_center_{foot}"))
        tips = center + unit * size / 2 + np.asarray(robot.com_offset) + np.array([0.0, model.foot_radius])
        ik = kin.inverse_kinematics(leg, tips, n_foot_angles=241)
        assert ik.reachable.all() and ik.error.max() < 1e-6, foot
        assert np.prod(size) > 2.5 * np.prod(seed.box_size), foot  # and much larger than the seed's box
        assert size[0] > 0.3 and size[1] > 0.2, foot


def test_a_box_beyond_the_reachable_set_is_refused_under_mjcf_limits():
    with pytest.raises(ConfigError, match="leaves the front foot's reachable set"):  # the reverted branch's box
        resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml", [*MJCF_ROBOT, "robot.box_size=[0.876, 0.379]"]))


def test_each_mjcf_foot_box_contains_the_common_box_and_lies_in_its_own_reachable_set():
    """The per-foot boxes (the mjcf default) relax the common box of one size (every plan of it still holds) and
    the hind foot, whose reachable set is the wider, gets a wider box; robot.box_size keeps the common box."""
    from cheetah_jax.leg_limits import inscribed_box
    from cheetah_jax.mjcf import model_xml
    from cheetah_jax.robot import reachable_sets

    own = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml", MJCF_ROBOT)).robot
    seed = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml", MJCF_ROBOT[1:])).robot  # same stance points
    reaches = reachable_sets(str(model_xml("halfcheetah_v5")), tuple(own.com_offset))
    common = inscribed_box(reaches, {f: np.asarray(getattr(seed, f"foot_center_{f}")) for f in reaches})
    for foot, reach in reaches.items():
        center, half = np.asarray(getattr(own, f"foot_center_{foot}")), np.asarray(own.box_size_of(foot)) / 2
        common_center, common_half = common[foot][1], np.asarray(common[foot][0]) / 2
        assert np.all(center - half <= common_center - common_half + 1e-12), foot
        assert np.all(common_center + common_half <= center + half + 1e-12), foot
        assert reach.holds_box(center, half), foot
    assert own.box_size_of("hind")[0] > 1.2 * common["hind"][0][0]
    kept = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml", [*MJCF_ROBOT, "robot.box_size=[0.3, 0.2]"]))
    assert kept.robot.box_size_hind is None and kept.robot.foot_center_hind == pytest.approx(common["hind"][1])


def test_mjcf_force_and_speed_bounds():
    """Force: the stronger leg's actuators through its Jacobian at q = 0 (at the bound one joint's torque is its
    gear); speeds: the body bound RL's 6-8 m/s fit under, the foot's twice it."""
    from cheetah_jax import kinematics as kin

    robot = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml", MJCF_ROBOT)).robot
    _, legs = _legs_and_gears()
    capacity = []
    for leg, gear in legs.values():
        jac = kin.tip_jacobian(leg, np.zeros(3))  # the contact point sits a fixed radius below the tip
        capacity.append(np.min(gear / np.abs(jac[1])))
        binding = np.argmin(gear / np.abs(jac[1]))
        assert abs(jac[1, binding]) * capacity[-1] == pytest.approx(gear[binding])
    assert robot.max_force_body_weights * robot.mass * robot.gravity == pytest.approx(max(capacity), rel=1e-6)
    assert 2.0 < robot.max_force_body_weights < 4.0
    assert (robot.max_body_speed, robot.max_foot_speed) == (10.0, 20.0)
    user = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml", [*MJCF_ROBOT, "robot.max_body_speed=8.0"])).robot
    assert (user.max_body_speed, user.max_foot_speed) == (8.0, 16.0)  # a value set in the config is kept
    with pytest.raises(ConfigError, match="beyond robot.max_body_speed = 10"):
        load_plan_config(CONFIGS / "tiny.toml", [*MJCF_ROBOT, "task.distance=7.0"])


def test_the_inscribed_box_is_the_largest_of_one_size_that_fits_each_foot_and_holds_its_stance_point():
    from cheetah_jax.leg_limits import ReachableSet, inscribed_box, per_foot_boxes

    cell = 0.01
    hind = np.zeros((60, 40), bool)
    hind[:, :12] = True  # an L: a 0.6 x 0.12 m band under a 0.1 x 0.4 m column, the stance point in both
    hind[:10, :] = True
    front = np.zeros((40, 40), bool)
    front[5:35, 5:35] = True  # a 0.3 x 0.3 m square: no box wider than 0.3 m
    reaches = {"front": ReachableSet(front, np.zeros(2), cell), "hind": ReachableSet(hind, np.zeros(2), cell)}
    stance = {"front": np.array([0.2, 0.2]), "hind": np.array([0.05, 0.05])}
    common = inscribed_box(reaches, stance)
    # 0.3 x 0.12 (the band cut to the square's width, 0.036 m^2) beats 0.1 x 0.3 (the column, 0.03 m^2); the box
    # keeps one cell off the edges of the cells on each side
    for foot, reach in reaches.items():
        size, center = common[foot]
        assert size == pytest.approx((0.3 - 2 * cell, 0.12 - 2 * cell)), foot
        assert reach.holds_box(center, np.array(size) / 2), foot
        assert not reach.holds_box(center, np.array(size) / 2 + 2 * cell), foot
    # per foot, each containing the common box: the front foot gets the whole square, the hind foot the whole band
    own = per_foot_boxes(reaches, stance)
    assert own["front"][0] == pytest.approx((0.3 - 2 * cell, 0.3 - 2 * cell))
    assert own["hind"][0] == pytest.approx((0.6 - 2 * cell, 0.12 - 2 * cell))
    for foot, reach in reaches.items():
        assert reach.holds_box(own[foot][1], np.array(own[foot][0]) / 2), foot


def test_the_running_box_is_the_widest_of_its_height_anywhere_in_the_reachable_set():
    from cheetah_jax.leg_limits import ReachableSet, widest_box

    cell = 0.01
    cells = np.zeros((60, 40), bool)
    cells[:, :12] = True  # an L: a 0.6 x 0.12 m band under a 0.1 x 0.4 m column
    cells[:10, :] = True
    reach = ReachableSet(cells, np.zeros(2), cell)
    for height, width in ((0.10, 0.6), (0.2, 0.1), (0.38, 0.1)):  # the band while it is high enough, then the column
        size, center = widest_box(reach, height)
        assert size == pytest.approx((width - 2 * cell, height)), height  # one cell off the edges on each side
        assert reach.holds_box(center, np.array(size) / 2), height
    with pytest.raises(ConfigError, match="robot.box_height = 0.45 m: no box that high"):
        widest_box(reach, 0.45)


def test_robot_box_height_gives_each_foot_its_running_box_and_refuses_what_would_size_it_twice():
    """On halfcheetah_v5 at 0.155 m: the boxes configs/gaits_running_box.toml sets by hand (where the best PPO
    policy's 8 m/s gait stands its feet), wider than the largest-area boxes; one line for a box sized twice."""
    from cheetah_jax.config.loading import load_toml

    running = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml", [*MJCF_ROBOT, "robot.box_height=0.155"])).robot
    largest = resolve_plan_config(load_plan_config(CONFIGS / "tiny.toml", MJCF_ROBOT)).robot
    by_hand = load_toml(CONFIGS / "gaits_running_box.toml")["base"]["robot"]
    for foot in ("front", "hind"):
        assert running.box_size_of(foot) == pytest.approx(by_hand[f"box_size_{foot}"], abs=1e-3), foot
        assert getattr(running, f"foot_center_{foot}") == pytest.approx(by_hand[f"foot_center_{foot}"], abs=1e-3)
        assert running.box_size_of(foot)[0] > largest.box_size_of(foot)[0] + 0.1, foot
    for extra, message in ((["robot.box_size=[0.3, 0.1]"], "both size the kinematic box"),
                           (["robot.box_height=-0.1"], "robot.box_height = -0.1 is impossible")):
        with pytest.raises(ConfigError, match=message):
            load_plan_config(CONFIGS / "tiny.toml", [*MJCF_ROBOT, "robot.box_height=0.155", *extra])
    with pytest.raises(ConfigError, match="needs robot.limits = 'mjcf'"):
        load_plan_config(CONFIGS / "tiny.toml", ["robot.box_height=0.155"])
