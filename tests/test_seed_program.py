"""The seed's program, whole: swing-foot clearance, foothold regions (stepping stones and gaps), and stance held
by foot positions, each on the exact solvers and checked by the verifier by name."""

from __future__ import annotations

import numpy as np
import pytest

from cheetah_jax.config import ConfigError, load_plan_config
from cheetah_jax.program import footholds
from cheetah_jax.solvers.run import run_solver
from cheetah_jax.verify import verify, verify_variables

from conftest import CONFIGS

CLEARANCE = 0.03  # m: the tiny instance's kinematic box (0.12 m tall) leaves no room for 0.05 m on "DH"


def tiny(*overrides: str):
    return load_plan_config(CONFIGS / "tiny.toml", overrides)


def fixed_schedule(schedule: str, *overrides: str):
    return run_solver(tiny('solver.name="fixed_schedule"', f'solver.fixed_schedule.schedule="{schedule}"', *overrides))


@pytest.fixture(scope="module")
def skimming():
    """"DH" without clearance: the front foot swings through phase 1 at the ground."""
    return fixed_schedule("DH")


def test_swing_clearance_lifts_the_swinging_foot_and_the_verifier_names_a_plan_that_skims(skimming):
    lifted = fixed_schedule("DH", f"program.swing_clearance={CLEARANCE}")
    assert skimming.status == lifted.status == "feasible"
    assert verify(lifted).ok and verify(skimming).ok
    problem = lifted.problem()
    middle = problem.middle_knots[1]  # phase 1: the front foot swings
    front = 0
    assert lifted.variables.foot_pos[middle, front, 1] >= CLEARANCE - 1e-6
    assert skimming.variables.foot_pos[middle, front, 1] < CLEARANCE / 2
    check = verify_variables(problem, skimming.variables)
    assert check.failed_groups == ["swing_clearance"]
    assert check.groups["swing_clearance"].knot == middle and check.groups["swing_clearance"].foot == "front"


@pytest.mark.parametrize("value, message", [(-0.01, "program.swing_clearance"), (0.5, "program.swing_clearance")])
def test_a_swing_clearance_out_of_range_is_a_config_error(value, message):
    with pytest.raises(ConfigError, match=message):
        tiny(f"program.swing_clearance={value}")


# ------------------------------------------------------------------------------------------ foothold regions
#: Tiny's front foot starts in [0.39, 0.66] and ends in [0.59, 0.86] (its kinematic box): a gap over [0.58, 0.68]
#: leaves no point it could stand on throughout, so it must lift and step.
GAP = ('terrain.kind="regions"', "terrain.regions=[[-1.5, 0.58, 0.0], [0.68, 2.0, 0.0]]")
STONES = ((-1.5, -0.3, 0.0), (0.3, 2.0, 0.0))  # the standing plan's feet (x = -+0.56) on one stone each
FRONT, HIND = 0, 1


@pytest.fixture(scope="module")
def stones(problem_factory):
    from test_verify import standing_variables

    problem = problem_factory(task="stand", phases=2, knots=3, terrain="regions", regions=STONES)
    region = np.zeros(problem.contact_shape + (2,))
    region[:, HIND, 0] = region[:, FRONT, 1] = 1.0
    return problem, standing_variables(problem)._replace(region=region)


def test_standing_on_two_stones_is_verified_and_a_foot_in_a_gap_is_named(stones, problem_factory):
    problem, v = stones
    assert verify_variables(problem, v).ok
    in_gap = problem_factory(task="stand", phases=2, knots=3, terrain="regions",
                             regions=(STONES[0], (0.6, 2.0, 0.0)))  # the front foot (0.56) now stands in the gap
    check = verify_variables(in_gap, v)
    assert check.failed_groups == ["foothold"]
    assert check.groups["foothold"].knot == 0 and check.groups["foothold"].foot == "front"


@pytest.mark.parametrize("bits, name", [((0.0, 0.0), "no region"), ((0.5, 0.5), "fractional")])
def test_a_stance_foot_must_choose_one_whole_region(stones, bits, name):
    problem, v = stones
    region = v.region.copy()
    region[1, FRONT] = bits
    check = verify_variables(problem, v._replace(region=region))
    assert check.failed_groups == ["foothold_choice"], name
    assert check.groups["foothold_choice"].knot == problem.knots_per_phase


def test_a_foot_below_a_raised_stone_fails_terrain(problem_factory, stones):
    _, v = stones
    raised = problem_factory(task="stand", phases=2, knots=3, terrain="regions",
                             regions=(STONES[0], (0.3, 2.0, 0.05)))
    check = verify_variables(raised, v)
    assert "terrain" in check.failed_groups and "foothold" not in check.failed_groups


def test_region_choices_are_one_region_per_stance_run_and_pruned_by_reach(problem_factory):
    from cheetah_jax.program import variable_bounds

    far = (5.0, 6.0, 0.0)  # beyond any foot's reach: never a choice
    problem = problem_factory(terrain="regions", regions=((-1.5, 0.58, 0.0), (0.68, 2.0, 0.0), far))
    bounds = variable_bounds(problem)
    standing = footholds.region_choices(problem, np.ones((2, 2)), *bounds)
    assert [footholds.label(problem, s) for s in standing] == ["DD 00/00", "DD 11/00"]  # the hind foot: stone 0 only
    stepping = footholds.region_choices(problem, np.array([[1.0, 1.0], [0.0, 1.0]]), *bounds)
    assert [footholds.label(problem, s) for s in stepping] == ["DH 0-/00", "DH 1-/00"]
    for schedule in standing + stepping:
        contact, region = footholds.split(schedule, problem.n_regions)
        assert np.array_equal(footholds.join(contact, region), schedule)
        assert np.array_equal(region.sum(axis=-1), contact)  # one region per stance, none in swing


@pytest.mark.parametrize("regions, message", [
    ("[]", "needs terrain.regions"),
    ("[[0.0, 0.0, 0.0]]", r"regions\[0\].*empty"),
    ("[[0.0, 1.0, 0.0], [0.5, 2.0, 0.1]]", r"regions\[1\] starts at 0.5 m, not after"),
    ("[[1.0, 2.0, 0.0], [0.0, 0.5, 0.1]]", r"regions\[1\] starts at 0 m, not after"),
])
def test_empty_overlapping_or_unordered_regions_are_one_line_config_errors(regions, message):
    with pytest.raises(ConfigError, match=message) as error:
        tiny('terrain.kind="regions"', f"terrain.regions={regions}")
    assert "\n" not in str(error.value)


def test_the_cli_refuses_overlapping_regions_with_exit_code_2(capsys):
    from cheetah_jax.cli import main

    code = main(["plan", str(CONFIGS / "tiny.toml"), "--set", 'terrain.kind="regions"',
                 "--set", "terrain.regions=[[0.0, 1.0, 0.0], [0.5, 2.0, 0.1]]"])
    assert code == 2
    assert "not after" in capsys.readouterr().err


@pytest.mark.parametrize("solver, overrides", [
    ("enumerate", ("solver.enumerate.workers=1",)),
    ("scip", ("solver.gap_limit=0.05",)),
    ("bonmin", ()),
    ("fixed_schedule", ('solver.fixed_schedule.schedule="DH"',)),
])
def test_every_exact_solver_certifies_a_plan_that_steps_over_the_gap(solver, overrides):
    plan = run_solver(tiny(*GAP, f'solver.name="{solver}"', "solver.time_limit=120", *overrides))
    assert plan.status in ("optimal", "feasible", "time_limit"), plan.solver.message
    assert verify(plan).ok
    problem, v = plan.problem(), plan.variables
    stance = v.contact > 0.5
    chosen = v.region.argmax(axis=-1)
    front_x = v.foot_pos[:, FRONT, 0]
    assert not stance[:, FRONT].all()  # the front foot has to lift
    for k, phase in enumerate(problem.phase_of_knot):
        if stance[phase, FRONT]:
            start, end, _ = problem.terrain.regions[chosen[phase, FRONT]]
            assert start - 1e-6 <= front_x[k] <= end + 1e-6
