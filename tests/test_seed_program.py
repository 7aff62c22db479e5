"""The seed's program, whole: swing-foot clearance, foothold regions (stepping stones and gaps), and stance held
by foot positions, each on the exact solvers and checked by the verifier by name."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cheetah_jax.config import ConfigError, load_plan_config
from cheetah_jax.program import Layout, contact_per_knot, footholds, nearest_stones, row_count, stance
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
    # the rest poses pin the boxes: the front foot starts in [0.39, 0.66] and ends in [0.59, 0.86], so standing
    # throughout it has no stone, and a stance that holds it at the start has stone 0 only
    assert footholds.region_choices(problem, np.ones((2, 2)), *bounds) == []
    stepping = footholds.region_choices(problem, np.array([[1.0, 1.0], [0.0, 1.0]]), *bounds)
    assert [footholds.label(problem, s) for s in stepping] == ["DH 0-/00"]
    landing = footholds.region_choices(problem, np.array([[0.0, 1.0], [1.0, 1.0]]), *bounds)
    assert [footholds.label(problem, s) for s in landing] == ["HD -1/00"]
    raised = problem_factory(terrain="regions", regions=((-1.5, 0.58, 0.0), (0.68, 2.0, 0.1)))  # above its end box
    assert footholds.region_choices(raised, np.array([[0.0, 1.0], [1.0, 1.0]]), *variable_bounds(raised)) == []
    for schedule in stepping + landing:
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


@pytest.fixture(scope="module")
def stepping():
    """"DH" over the gap (Ipopt): the front foot stands on the first stone, then swings over the gap."""
    return fixed_schedule("DH", *GAP)


def assert_steps_over_the_gap(plan):
    assert plan.status in ("optimal", "feasible", "time_limit"), plan.solver.message
    assert verify(plan).ok
    problem, v = plan.problem(), plan.variables
    stance, chosen = v.contact > 0.5, v.region.argmax(axis=-1)
    assert not stance[:, FRONT].all()  # the front foot has to lift
    for k, phase in enumerate(problem.phase_of_knot):
        for foot in (FRONT, HIND):
            if stance[phase, foot]:
                start, end, _ = problem.terrain.regions[chosen[phase, foot]]
                assert start - 1e-6 <= v.foot_pos[k, foot, 0] <= end + 1e-6


@pytest.mark.parametrize("solver, overrides", [
    ("enumerate", ("solver.enumerate.workers=1",)),
    # batch 1: the fixed-contact program the relaxed planner's schedule search compiles for the gap (one program)
    ("enumerate", ("solver.enumerate.backend='jax'", "solver.enumerate.batch=1")),
])
def test_the_enumeration_over_contacts_and_regions_certifies_a_plan_that_steps_over_the_gap(solver, overrides,
                                                                                              stepping):
    plan = run_solver(tiny(*GAP, f'solver.name="{solver}"', "solver.time_limit=600", *overrides))
    assert_steps_over_the_gap(plan)
    assert plan.objective <= stepping.objective * (1 + 1e-6)  # "DH" is one of the schedules it solves
    labels = {row["sequence"] for row in plan.solver.details["table"]}
    assert "DH 0-/00" in labels and all(" " in label for label in labels)  # contact letters and regions


#: A step up the front foot climbs on three phases of two knots: it starts on the ground in [0.39, 0.58] and can end
#: on the raised stone in [0.68, 0.86]; 0.05 m, as the tiny task's level end pose leaves it at most 0.072 m above
#: the ground (its box). Two phases have no schedule that ends standing on it ("DH" lifts the front foot for good).
STEP = ('terrain.kind="regions"', "terrain.regions=[[-1.5, 0.58, 0.0], [0.68, 2.0, 0.05]]", "grid.phases=3",
        "grid.knots_per_phase=2")


def test_the_enumeration_certifies_the_step_task_and_the_plan_that_climbs_onto_the_stone():
    """Every contact sequence and region choice by Ipopt, stopped at 80 iterations each (the five that converge
    need at most 53): the best plan and the climb "DHD" (front foot down on the stone at its height) certified."""
    plan = run_solver(tiny(*STEP, 'solver.name="enumerate"', "solver.enumerate.workers=1",
                           "solver.enumerate.max_iter=80", "solver.time_limit=600"))
    assert plan.status == "feasible" and verify(plan).ok, plan.solver.message
    rows = {row["sequence"]: row for row in plan.solver.details["table"]}
    assert rows["DHD 0-1/000"]["verified"] and plan.objective <= rows["DHD 0-1/000"]["cost"]
    climbing = fixed_schedule("DHD", *STEP)  # the same schedule (its regions chosen by the bounds), its plan
    assert climbing.objective == pytest.approx(rows["DHD 0-1/000"]["cost"], rel=1e-6)
    v = climbing.variables
    assert v.contact[-1, FRONT] == 1.0 and v.region[-1, FRONT].argmax() == 1
    assert v.foot_pos[-1, FRONT, 1] == pytest.approx(0.05, abs=1e-6)


def test_a_stance_run_takes_the_nearest_stone_it_may_stand_on(problem_factory):
    """The front foot's last run of "DHD" is nearer the first stone at its guess (x = 0.69) but its end pose keeps
    it in [0.59, 0.86]: the schedule gives it the far, raised stone (the relaxed planner's and fixed_schedule's
    choice of regions)."""
    problem = problem_factory(phases=3, terrain="regions", regions=((-1.5, 0.58, 0.0), (0.81, 2.0, 0.05)))
    contact = np.array([[1.0, 1.0], [0.0, 1.0], [1.0, 1.0]])
    guess_x = footholds.nominal_foot_x(problem, contact)[-1, FRONT]
    assert np.argmin(problem.terrain.distance(guess_x)) == 0
    schedule = nearest_stones.with_nearest_regions(problem, contact)
    assert footholds.label(problem, schedule) == "DHD 0-1/000"


def test_stone_choices_put_the_relaxations_stones_first_then_the_nearest(problem_factory):
    """The front foot's first run may stand on either stone and its guess (x = 0.58) is on stone 1; the hind
    foot's run on stone 0 only. Without a relaxation the nearest stone comes first; a relaxation leaning on stone 0
    for the front foot puts that choice first."""
    problem = problem_factory(phases=2, terrain="regions", regions=((-1.5, 0.5, 0.0), (0.55, 2.0, 0.0)))
    contact = np.array([[1.0, 0.0], [0.0, 1.0]])
    labels = [footholds.label(problem, s) for s in nearest_stones.stone_choices(problem, contact)]
    assert labels == ["FH 1-/-0", "FH 0-/-0"]
    assert footholds.label(problem, nearest_stones.with_nearest_regions(problem, contact)) == labels[0]
    relaxed = np.zeros((2, 2, 2))
    relaxed[0, FRONT, 0] = 0.3
    assert [footholds.label(problem, s) for s in nearest_stones.stone_choices(problem, contact, relaxed)] == \
        labels[::-1]
    assert footholds.label(problem, nearest_stones.with_nearest_regions(problem, contact, relaxed)) == labels[1]
    with pytest.raises(ValueError, match="relaxed_region has shape"):
        nearest_stones.stone_choices(problem, contact, np.zeros((2, 2)))


def test_the_enumeration_solves_the_gaits_and_the_nearest_stones_first(problem_factory):
    """The enumeration's order (the best of a finished run does not depend on it): contact sequences by their
    distance to the textbook gaits ("DDDD", "D.DD", ... on 4 phases from rest to rest; "D.DF", one flip from
    "D.DD", before "FFFF", two from "FHFH"), and each sequence's stone choices nearest first, as
    ``stone_choices`` orders them without a relaxation (the front foot's guess, x = 0.58, is on stone 1)."""
    from cheetah_jax.program import gaits, variable_bounds
    from cheetah_jax.solvers.enumerate import all_schedules

    problem = problem_factory(phases=4)
    ordered = [program_label(s) for s in gaits.likely_first(problem, all_schedules(4))]
    assert ordered[:4] == ["DDDD", "D.DD", "DD.D", "D..D"] and sorted(ordered) == sorted(map(program_label,
                                                                                             all_schedules(4)))
    assert ordered.index("D.DF") < ordered.index("FFFF")
    stones = problem_factory(phases=2, terrain="regions", regions=((-1.5, 0.5, 0.0), (0.55, 2.0, 0.0)))
    contact = np.array([[1.0, 0.0], [0.0, 1.0]])
    enumerated = footholds.region_choices(stones, contact, *variable_bounds(stones))
    assert [footholds.label(stones, s) for s in enumerated] == ["FH 1-/-0", "FH 0-/-0"]
    assert [footholds.label(stones, s) for s in enumerated] == [
        footholds.label(stones, s) for s in nearest_stones.stone_choices(stones, contact)]


def program_label(schedule) -> str:
    from cheetah_jax.program import sequence_label

    return sequence_label(schedule)


def test_the_plan_figure_draws_the_stones_and_the_feet_on_them(stepping, tmp_path, monkeypatch):
    """The PNG's side view (its first panel): one grey patch per stone in view, the gap between them open, and
    every stance foot drawn on its stone."""
    from matplotlib.collections import PolyCollection

    from cheetah_jax import plots

    figures = []
    monkeypatch.setattr(plots, "save_figure", lambda fig, path, **kwargs: figures.append(fig) or path)
    plots.plot_plan(stepping, tmp_path / "plan.png")
    side = figures[0].axes[0]
    spans = [(path.vertices[:, 0].min(), path.vertices[:, 0].max()) for patch in side.collections
             if isinstance(patch, PolyCollection) for path in patch.get_paths()]
    assert len(spans) == 2 and spans[0][1] == pytest.approx(0.58) and spans[1][0] == pytest.approx(0.68)
    stance = contact_per_knot(stepping.problem(), stepping.variables.contact) > 0.5
    drawn = [np.sort(line.get_xdata()) for line in side.lines if line.get_marker() == "o"]
    feet_x = stepping.variables.foot_pos[..., 0]
    assert len(drawn) == 2 and all(np.allclose(drawn[foot], np.sort(feet_x[stance[:, foot], foot])) for foot in (0, 1))


def test_the_relaxed_planner_steps_over_the_gap_at_the_exact_cost(stepping):
    """Region bits relaxed with the contacts; "DH" needs 281 interior-point iterations (more than the default 150
    of the schedule search), each stance on the stone nearest to it."""
    plan = run_solver(tiny(*GAP, 'solver.name="relaxed"', "solver.relaxed.search_iterations=500",
                           "solver.time_limit=600"))
    assert_steps_over_the_gap(plan)
    assert plan.objective <= stepping.objective * 1.01


def test_scip_and_bonmin_certify_the_stepping_plan_on_their_own_rows(stepping):
    assert_steps_over_the_gap(stepping)
    scip = run_solver(tiny(*GAP, 'solver.name="scip"', "solver.node_limit=20", "solver.time_limit=600"),
                      start=stepping)
    assert scip.solver.start.accepted, scip.solver.start.reason  # SCIP's rows hold the plan at its tolerances
    assert_steps_over_the_gap(scip)
    assert scip.solver.dual_bound <= scip.objective * (1 + 1e-9)
    bonmin = run_solver(tiny(*GAP, 'solver.name="bonmin"', "solver.node_limit=20", "solver.time_limit=600"),
                        start=stepping)
    assert_steps_over_the_gap(bonmin)


def test_the_foothold_hull_rows_hold_every_certified_plan_and_cut_a_foot_split_between_two_stones(
        stepping, problem_factory):
    """The hull rows SCIP gets (``solver.scip.foothold_hull``) are valid: the certified gap plan satisfies them.
    They are tighter than the program's big-M rows: a front foot half on each of two stones at knot 0 (its x range
    [0.39, 0.66] there) stands at most at (0.45 + 0.66) / 2 = 0.555 by the hull, anywhere by big-M."""
    from test_verify import standing_variables

    from cheetah_jax.config import ScipOptions
    from cheetah_jax.program import NUMPY, constraints
    from cheetah_jax.solvers import tightening

    problem = stepping.problem()
    rows = tightening.foothold_hull_rows(problem, stepping.variables, *tightening.solver_bounds(problem, ScipOptions()))
    assert set(rows) == {f"foothold_hull_{axis}_{side}" for axis in "xy" for side in ("low", "high")}
    assert max(float(np.max(r)) for r in rows.values()) <= 1e-5  # the verifier's tolerance on scaled rows

    three = problem_factory(task="stand", phases=2, knots=3, terrain="regions",
                            regions=((-1.5, -0.3, 0.0), (0.3, 0.45, 0.0), (0.5, 2.0, 0.0)))
    v = standing_variables(three)
    region = np.zeros(three.contact_shape + (3,))
    region[:, HIND, 0] = 1.0
    region[:, FRONT] = (0.0, 0.5, 0.5)
    foot_pos = v.foot_pos.copy()
    foot_pos[:, FRONT, 0] = 0.6
    split = v._replace(region=region, foot_pos=foot_pos)
    assert float(np.max(constraints.foothold(three, split, NUMPY))) <= 0.0
    hull = tightening.foothold_hull_rows(three, split, *tightening.solver_bounds(three, ScipOptions()))
    assert hull["foothold_hull_x_high"][0, FRONT] > 0.1


@pytest.mark.parametrize("rounding", [True, False])
def test_scip_from_nothing_finds_the_gap_plan_with_its_nlp_rounding_and_not_without(rounding):
    """20 nodes of SCIP cold on the tiny gap: its own heuristics find no plan; the NLP rounding heuristic hands it
    a certified one (the rounded schedule of a node LP, solved by Ipopt), which SCIP keeps as its incumbent."""
    plan = run_solver(tiny(*GAP, 'solver.name="scip"', "solver.node_limit=20", "solver.time_limit=600",
                           f"solver.scip.nlp_rounding={str(rounding).lower()}"))
    details = plan.solver.details
    if not rounding:
        assert plan.status == "no_solution" and details["nlp_rounding"] is None
        return
    assert details["nlp_rounding"]["plans_stored"] >= 1, details["nlp_rounding"]
    from cheetah_jax.cli.plan import summarize

    kept = details["nlp_rounding"]["plans_stored"]
    assert "search      20 nodes; its NLP rounding solved" in summarize(plan) and f"SCIP kept {kept}" in summarize(plan)
    assert_steps_over_the_gap(plan)
    assert plan.solver.dual_bound <= plan.objective * (1 + 1e-9)


def test_scip_root_options_set_scips_parameters():
    import pyscipopt

    from cheetah_jax.config import ScipOptions
    from cheetah_jax.solvers import scip

    model = pyscipopt.Model()
    scip.configure(model, tiny().solver, ScipOptions(obbt=False, root_cut_rounds=5), 10.0)
    assert model.getParam("propagating/obbt/freq") == -1 and model.getParam("separating/maxroundsroot") == 5
    for bad in ("solver.scip.rounding_stones=0", "solver.scip.rounding_iterations=0", "solver.scip.root_cut_rounds=-2"):
        with pytest.raises(ConfigError, match="solver.scip"):
            tiny(bad)


# ------------------------------------------------------------------------------------------ stance forms
@pytest.fixture(scope="module")
def both_forms():
    """"DH" on the tiny instance in either stance form."""
    return {form: fixed_schedule("DH", f'program.stance="{form}"') for form in ("velocity", "position")}


def test_a_plan_of_either_stance_form_converted_passes_the_other_forms_verifier(both_forms):
    for form, plan in both_forms.items():
        assert plan.status == "feasible" and verify(plan).ok, form
        other = dataclasses.replace(plan.problem(), stance="velocity" if form == "position" else "position")
        converted = stance.in_stance_form(other, plan.variables)
        assert np.shape(converted.foot_vel)[-1] == (2 if other.stance == "velocity" else 0)
        check = verify_variables(other, converted)
        assert check.ok, (form, check.summary())


def test_a_stance_foot_that_slides_fails_stance_hold_in_the_position_form(both_forms):
    plan = both_forms["position"]
    problem, v = plan.problem(), plan.variables
    foot_pos = np.array(v.foot_pos)
    foot_pos[2:, 1, 0] += 1e-3  # the hind foot, in stance throughout, slides 1 mm after knot 1
    check = verify_variables(problem, v._replace(foot_pos=foot_pos))
    assert "stance_hold" in check.failed_groups
    assert check.groups["stance_hold"].knot == 1 and check.groups["stance_hold"].foot == "hind"


def program_size(problem) -> tuple[int, int]:
    """Variables and rows (equalities and inequalities) of the program."""
    return Layout(problem).size, row_count(problem)


@pytest.mark.parametrize("task", ["translate", "periodic"])
def test_the_position_form_has_fewer_variables_and_rows(problem_factory, task):
    n = 4 * 10 + 1
    velocity = program_size(problem_factory(task=task, phases=4, knots=10, duration=1.0))
    position = program_size(problem_factory(task=task, phases=4, knots=10, duration=1.0, stance="position"))
    assert position[0] == velocity[0] - 4 * n  # no foot velocities
    # out: 4 N foot dynamics rows, 8 (N+1) velocity big-M rows (4 per foot), and for a periodic task the 4 boundary
    # rows on the foot velocities; in: 8 N displacement rows (8 (N+1) for a periodic task, see stance_hold)
    assert position[1] == velocity[1] - (4 * (n - 1) + (4 if task == "periodic" else 8))
