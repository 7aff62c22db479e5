"""The verifier certifies a feasible standing plan and names the group of every planted violation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cheetah_jax.cli import main as cli_main
from cheetah_jax.plan import Plan, load_plan, make_plan, save_plan
from cheetah_jax.program import NUMPY, Variables, objective, torque
from cheetah_jax.solvers.output import SolverOutput, SolverReport, StartUse
from cheetah_jax.solvers.status import PlanStatus
from cheetah_jax.verify import verify
from conftest import replace

FRONT, HIND = 0, 1
FOOT_X = 0.56  # symmetric about the CoM and inside both kinematic boxes


def standing_variables(problem) -> Variables:
    """At rest at the nominal height on both feet, each carrying m g / 2: every constraint holds exactly."""
    n = problem.n_knots
    body = np.zeros((n, 6))
    body[:, 1] = problem.nominal_height
    foot_pos = np.zeros((n, 2, 2))
    foot_pos[:, FRONT, 0], foot_pos[:, HIND, 0] = FOOT_X, -FOOT_X
    force = np.zeros((n, 2, 2))
    force[:, :, 1] = problem.body_weight / 2
    return Variables(body=body, foot_pos=foot_pos, foot_vel=np.zeros((n, 2, 2)), force=force,
                     contact=np.ones(problem.contact_shape),
                     durations=np.full(problem.n_phases, problem.duration / problem.n_phases),
                     region=np.zeros(problem.contact_shape + (0,)))


@pytest.fixture(scope="module")
def stand(config_factory, problem_factory):
    kwargs = dict(task="stand", phases=2, knots=3)
    return config_factory(**kwargs), problem_factory(**kwargs)


def plan_of(cfg, problem, v):
    return make_plan(cfg, v, PlanStatus.FEASIBLE.value, float(objective(problem, v, NUMPY)), SolverReport("test"))


def test_standing_on_both_feet_with_half_the_weight_each_satisfies_everything(stand):
    cfg, problem = stand
    v = standing_variables(problem)
    assert np.allclose(torque(v.body, v.foot_pos, v.force), 0.0)
    result = verify(plan_of(cfg, problem, v))
    assert result.ok, result.summary()
    assert set(result.groups) == {"body_dynamics", "foot_dynamics", "contact", "stance_hold", "terrain",
                                  "swing_clearance", "foothold", "foothold_choice", "kinematics", "friction",
                                  "boundary", "timing"}


def plant_force_in_swing(problem, v):
    contact = v.contact.copy()
    contact[1, FRONT] = 0.0  # front foot declared in swing in phase 1, yet it still pushes
    return v._replace(contact=contact), "contact", problem.knots_per_phase, "front"


def plant_foot_moving_in_stance(problem, v):
    k = 2
    h = problem.duration / problem.n_intervals
    foot_vel, foot_pos = v.foot_vel.copy(), v.foot_pos.copy()
    foot_vel[k, HIND, 1] = 0.01  # lifts while in stance (vertical motion leaves the torque unchanged)
    foot_pos[k + 1:, HIND, 1] += 0.01 * h
    return v._replace(foot_vel=foot_vel, foot_pos=foot_pos), "contact", k, "hind"


def plant_foot_below_ground(problem, v):
    foot_pos = v.foot_pos.copy()
    foot_pos[:, HIND, 1] = -0.01
    return v._replace(foot_pos=foot_pos), "terrain", 0, "hind"


def plant_box_violated(problem, v):
    foot_pos = v.foot_pos.copy()
    foot_pos[:, FRONT, 0] += 0.2  # both feet spread symmetrically: torque stays zero
    foot_pos[:, HIND, 0] -= 0.2
    return v._replace(foot_pos=foot_pos), "kinematics", 0, None


def plant_friction_exceeded(problem, v):
    force = v.force.copy()
    push = 0.8 * problem.body_weight / 2  # mu = 0.4 allows only half of this
    force[:, FRONT, 0], force[:, HIND, 0] = push, -push  # no net force, no net torque
    return v._replace(force=force), "friction", 0, None


def plant_dynamics_broken(problem, v):
    body = v.body.copy()
    body[3, 3] = 0.05
    return v._replace(body=body), "body_dynamics", 2, None


def plant_fractional_contact(problem, v):
    contact = v.contact.copy()
    contact[0, HIND] = 0.5
    return v._replace(contact=contact), "contact", 0, "hind"


PLANTS = [plant_force_in_swing, plant_foot_moving_in_stance, plant_foot_below_ground, plant_box_violated,
          plant_friction_exceeded, plant_dynamics_broken, plant_fractional_contact]


@pytest.mark.parametrize("plant", PLANTS, ids=lambda f: f.__name__.removeprefix("plant_"))
def test_verifier_names_the_group_of_a_planted_violation(stand, plant):
    cfg, problem = stand
    v, group, knot, foot = plant(problem, standing_variables(problem))
    result = verify(plan_of(cfg, problem, v))
    assert not result.ok
    assert result.failed_groups == [group]
    check = result.groups[group]
    assert check.knot == knot
    if foot is not None:
        assert check.foot == foot


def test_each_foot_is_held_to_its_own_box(stand):
    """A hind foot beyond the front foot's box but inside its own: certified with a box per foot, rejected (the
    hind foot's kinematics rows) when the front foot's box is the size of both."""
    cfg, problem = stand
    back = 0.1  # the hind foot stands this much further back; the front foot carries more, so no net torque
    v = standing_variables(problem)
    foot_pos, force = v.foot_pos.copy(), v.force.copy()
    foot_pos[:, HIND, 0] -= back
    force[:, FRONT, 1] = problem.body_weight * (FOOT_X + back) / (2 * FOOT_X + back)
    force[:, HIND, 1] = problem.body_weight - force[:, FRONT, 1]
    v = v._replace(foot_pos=foot_pos, force=force)
    offset = np.abs(foot_pos[0, :, 0] - problem.foot_center[:, 0])  # the body sits at x = 0, level
    front_box = (2 * offset[FRONT] + 0.01, cfg.robot.box_size[1])
    assert offset[FRONT] < front_box[0] / 2 < offset[HIND] < problem.box_half[HIND, 0]
    per_foot = replace(cfg, robot=replace(cfg.robot, box_size_front=front_box))  # the hind foot keeps box_size
    result = verify(plan_of(per_foot, problem, v))
    assert result.ok, result.summary()
    result = verify(plan_of(replace(cfg, robot=replace(cfg.robot, box_size=front_box)), problem, v))
    assert result.failed_groups == ["kinematics"] and result.groups["kinematics"].foot == "hind"


def test_plan_file_round_trip_and_the_verify_command(stand, tmp_path, capsys):
    cfg, problem = stand
    v = standing_variables(problem)
    path = save_plan(tmp_path / "plan.json", plan_of(cfg, problem, v))
    data = json.loads(path.read_text())
    assert data["format"] == "cheetah-plan/1"
    assert len(data["t"]) == problem.n_knots and len(data["phase_durations"]) == problem.n_phases
    assert set(data["front"]) == {"px", "py", "vx", "vy", "fx", "fy", "contact"}
    loaded = load_plan(path)
    assert all(np.array_equal(a, b) for a, b in zip(loaded.variables, v))
    assert cli_main(["verify", str(path)]) == 0
    assert cli_main(["verify", str(path), "--json"]) == 0
    bad, *_ = plant_foot_below_ground(problem, v)
    bad_path = save_plan(tmp_path / "bad.json", plan_of(cfg, problem, bad))
    capsys.readouterr()
    assert cli_main(["verify", str(bad_path), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert report["terrain"]["foot"] == "hind" and report["terrain"]["max_violation"] == pytest.approx(0.01)


def test_a_tampered_time_axis_fails_timing(stand, tmp_path):
    cfg, problem = stand
    path = save_plan(tmp_path / "plan.json", plan_of(cfg, problem, standing_variables(problem)))
    data = json.loads(path.read_text())
    data["t"][-1] += 0.1
    result = verify(Plan.from_dict(data))
    assert result.failed_groups == ["timing"]


def test_run_solver_downgrades_a_claim_the_verifier_rejects(config_factory, monkeypatch):
    from cheetah_jax.solvers import run as solver_run
    from cheetah_jax.program import initial_guess

    def overconfident(problem, options, start, tol):
        return SolverOutput(initial_guess(problem), PlanStatus.OPTIMAL, None,
                            start=StartUse(False), details={"note": "claims too much"})

    monkeypatch.setattr(solver_run, "get_solver", lambda name: overconfident)  # in place of the config's solver
    cfg = config_factory()
    plan = solver_run.run_solver(cfg)
    assert plan.status == PlanStatus.FAILED_VERIFICATION.value
    assert plan.solver.claimed_status == "optimal"
    assert plan.solver.verification.ok is False
    assert plan.objective is not None


def test_plans_written_before_the_scip_bound_option_changed_still_load(stand, tmp_path):
    cfg, problem = stand
    path = save_plan(tmp_path / "plan.json", plan_of(cfg, problem, standing_variables(problem)))
    data = json.loads(path.read_text())
    data["config"]["solver"]["scip"]["objective_bound"] = False
    assert verify(Plan.from_dict(data)).ok
    assert Plan.from_dict(data).plan_config().solver.scip.objective_bound == "off"


def test_run_solver_gives_the_solver_its_tolerance_and_zero_means_zero(stand, monkeypatch):
    from cheetah_jax.solvers import run as solver_run
    from cheetah_jax.verify import verify_variables

    seen = []

    def recording(problem, options, start, tol):
        seen.append(tol)
        v = standing_variables(problem)
        assert verify_variables(problem, v, tol).ok  # standing still satisfies every row exactly
        return SolverOutput(v, PlanStatus.FEASIBLE, None, start=StartUse(False))

    monkeypatch.setattr(solver_run, "get_solver", lambda name: recording)  # in place of the config's solver
    cfg, _ = stand
    for tol, expected in ((None, 1e-5), (0.0, 0.0), (1e-3, 1e-3)):
        plan = solver_run.run_solver(cfg, tol=tol)
        assert seen[-1] == expected and plan.solver.verification.tol == expected
    assert plan.status == PlanStatus.FEASIBLE.value
