"""The stage-ordered programs (fixed and relaxed contacts, traced task numbers) and the schedule search's
candidates (roundings, multiplier-priced flips, cyclic shifts). Host-side and small: no interior-point solve."""

from types import SimpleNamespace

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from cheetah_jax import program  # noqa: E402
from cheetah_jax.relaxed.second_order import schedule_search as ss  # noqa: E402
from cheetah_jax.relaxed.second_order import staged  # noqa: E402

from conftest import make_config, make_problem, replace  # noqa: E402


@pytest.mark.parametrize("contact_per", ["phase", "knot"])
@pytest.mark.parametrize("task", ["translate", "periodic"])
def test_relaxed_program_orders_every_variable_once_and_round_trips(task, contact_per):
    problem = make_problem(task=task, contact_per=contact_per)
    sp = staged.relaxed_program(problem)
    assert sorted(sp.order.tolist()) == list(range(sp.layout.size))  # contacts are variables here
    guess = program.initial_guess(problem)
    back = sp.to_variables(sp.to_x(guess))
    for part, expected in zip(back, guess):
        np.testing.assert_array_equal(part, expected)
    structure = sp.nlp.structure
    contacts_in_stages = contact_per == "knot"
    fixed = staged.fixed_program(problem).nlp.structure
    assert structure.stage_size == fixed.stage_size + (2 if contacts_in_stages else 0)
    knot_zero_contacts = 2 if task == "periodic" else 0  # a periodic task carries knot 0 among the globals
    assert structure.n_globals == fixed.n_globals + (knot_zero_contacts if contacts_in_stages else 2 * problem.n_phases)


def test_programs_are_built_once_per_structure_and_read_the_task_numbers_they_are_given():
    slow, fast = make_problem(task="periodic", speed=0.5), make_problem(task="periodic", speed=1.0)
    assert staged.fixed_program(slow) is staged.fixed_program(fast)
    sp = staged.fixed_program(slow)
    schedule = np.ones(slow.contact_shape)
    x = sp.to_x(program.initial_guess(slow, schedule))
    rows = {p.speed: np.asarray(sp.nlp.equalities(x, staged.FixedParams(staged.numeric(p), schedule)))
            for p in (slow, fast)}
    expected = {p.speed: program.equality_residuals(p, program.initial_guess(slow, schedule), np) for p in (slow, fast)}
    for speed in rows:
        np.testing.assert_allclose(rows[speed], expected[speed], atol=1e-12)
    assert not np.allclose(rows[0.5], rows[1.0])  # the speed reaches the periodic rows


def test_one_program_serves_every_slope_angle_and_reads_the_angle_it_is_given():
    gentle, steep = make_problem(terrain="slope", angle_deg=4.0), make_problem(terrain="slope", angle_deg=-8.0)
    assert gentle.structure == steep.structure
    assert staged.fixed_program(gentle) is staged.fixed_program(steep)
    sp = staged.fixed_program(gentle)
    schedule = np.ones(gentle.contact_shape)
    guess = program.initial_guess(gentle, schedule)
    x, rows = sp.to_x(guess), {}
    for p in (gentle, steep):
        params = staged.FixedParams(staged.numeric(p), schedule)
        gap = guess.foot_pos[..., 1] - p.terrain.height(guess.foot_pos[..., 0], np)  # every foot down
        expected = np.concatenate([program.equality_residuals(p, guess, np), (gap / p.big_m_height).ravel()])
        rows[p.terrain.angle] = np.asarray(sp.nlp.equalities(x, params))
        np.testing.assert_allclose(rows[p.terrain.angle], expected, atol=1e-12)
        inequalities = np.asarray(sp.nlp.inequalities(x, params))
        live = inequalities != -1.0  # a standing foot's terrain rows are inert (their equality is above)
        np.testing.assert_allclose(inequalities[live], program.inequality_residuals(p, guess, np)[live], atol=1e-12)
    assert not np.allclose(*rows.values())  # the angle reaches the rows
    assert make_problem(terrain="slope", angle_deg=4.0).structure != make_problem().structure


def test_scholtes_rows_vanish_on_binary_plans_and_cut_fractional_contacts():
    problem = make_problem()
    guess = program.initial_guess(problem, program.parse_sequence("DH"))  # stance feet on the ground
    guess = guess._replace(foot_vel=np.zeros_like(guess.foot_vel))  # and still; swinging feet carry no force
    assert np.max(np.abs(np.asarray(staged.scholtes_rows(problem, guess, 0.0)))) <= 1e-12
    stance = guess._replace(contact=np.full(problem.contact_shape, 0.5))
    assert np.max(np.asarray(staged.scholtes_rows(problem, stance, 0.0))) > 1e-3  # a half contact that pushes


def test_candidates_start_with_the_roundings_then_the_flips_the_multipliers_price_cheapest():
    problem = make_problem()  # 2 phases: 4 contact bits
    relaxed = np.array([[[0.9, 0.2], [0.6, 0.0]]])  # rounds to [[1, 0], [1, 0]] = "FF"; leans on the hind foot: "DF"
    gradient = np.zeros_like(relaxed)
    gradient[0, 1, 1] = -1.0  # raising the hind contact of phase 2 would lower the Lagrangian
    gradient[0, 0, 1] = +1.0  # raising the hind contact of phase 1 would raise it
    batch = ss.candidates(problem, relaxed, gradient, flips=1, width=5)
    labels = [program.sequence_label(s) for s in batch]
    assert labels[:3] == ["FF", "DF", "FD"] and len(labels) == 5
    assert ss.candidates(problem, relaxed, gradient, flips=0, width=5).shape == (2, 2, 2)
    solved = {ss.canonical(s) for s in batch[:2]}
    rest = ss.candidates(problem, relaxed, gradient, flips=1, width=5, exclude=solved)
    assert [program.sequence_label(s) for s in rest][:3] == labels[2:]


def test_a_periodic_roundings_cyclic_shifts_come_right_after_it():
    periodic, translate = make_problem(task="periodic", phases=4), make_problem(phases=4)
    bound = program.parse_sequence("H.F.")
    assert ss.shifts_are_gaits(periodic) and not ss.shifts_are_gaits(translate)
    batch = ss.candidates(periodic, bound[None], np.zeros((1, 4, 2)), flips=1, width=4)
    assert [program.sequence_label(s) for s in batch[:1]] == ["H.F."]
    assert sorted(program.sequence_label(s) for s in batch[1:4]) == [".F.H", ".H.F", "F.H."]
    assert len(ss.candidates(translate, bound[None], np.zeros((1, 4, 2)), flips=0, width=4)) == 1


class Landscape:
    """A stand-in for the fixed-contact solves on 4 phases: a schedule is feasible when its first and last phases
    have a foot down, and costs its Hamming distance to ``target``; its prices point away from the target (the
    multipliers mislead), so the search must solve every neighbour, not only those its prices favour."""

    def __init__(self, target: str, decoy: str | None = None, stalls: tuple[str, ...] = ()):
        self.target = program.parse_sequence(target)
        self.decoy = None if decoy is None else program.parse_sequence(decoy)  # a second basin, its floor at 0.5
        self.stalls = set(stalls)  # schedules whose solve the early infeasibility stop ends (when it is on)
        self.batches: list[list[str]] = []
        self.starts: list = []
        self.early_stops: list[bool] = []

    def __call__(self, batch, deadline, starts=None, early_stop=True):
        self.batches.append([program.sequence_label(s) for s in batch])
        self.starts.append(starts)
        self.early_stops.append(early_stop)
        out = []
        for s in batch:
            stalled = early_stop and program.sequence_label(s) in self.stalls
            ok = bool(s[0].any() and s[-1].any()) and not stalled
            cost = float(np.abs(s - self.target).sum())
            if self.decoy is not None:
                cost = min(cost, float(np.abs(s - self.decoy).sum()) + 0.5)
            row = {"schedule": program.sequence_label(s), "status": ss.STOPPED_EARLY if stalled else "converged",
                   "iterations": 1,
                   "objective": cost, "verified": ok, "max_violation": 0.0 if ok else 1.0,
                   "failed_groups": [] if ok else ["contact"]}
            check = SimpleNamespace(ok=ok, max_violation=row["max_violation"])
            out.append(ss.Solved(row, None, check, lambda s=s: np.where(s == self.target, -1.0, 1.0),
                                 x=np.ravel(s).copy()))  # a stand-in "solution": the schedule's bits
        return out


def test_the_search_ends_at_a_schedule_whose_every_one_flip_neighbour_is_solved_and_none_cheaper():
    problem = make_problem(phases=4)
    options = replace(make_config(phases=4).solver.relaxed, search_width=3, search_flips=2, search_rounds=2)
    landscape = Landscape("D.DD")
    relaxed = program.parse_sequence("HFH.")[None] * 0.9  # rounds to HFH. (infeasible: its last phase is flight)
    found = ss.search(problem, relaxed, np.zeros_like(relaxed), options, tol=1e-5, solve=landscape)
    labels = [row["schedule"] for row in found.rows]
    assert len(labels) == len(set(labels))  # no schedule solved twice
    assert found.best is not None and found.rows[found.best]["schedule"] == "D.DD" and found.one_flip_optimal
    best = program.parse_sequence("D.DD")
    assert {program.sequence_label(s) for s in ss.flipped(best, 1)} <= set(labels)
    assert all(len(batch) <= 3 for batch in landscape.batches)
    # A two-flip move is tried only once every one-flip neighbour of the best schedule by then is solved.
    for i, row in enumerate(found.rows):
        if row["move"] == "two-flip":
            earlier = found.rows[:i]
            best_then = min((r for r in earlier if r["verified"]), key=lambda r: r["objective"])
            neighbours = ss.flipped(program.parse_sequence(best_then["schedule"]), 1)
            assert {program.sequence_label(s) for s in neighbours} <= {r["schedule"] for r in earlier}
    assert sum(row["move"] == "two-flip" for row in found.rows) <= 2 * 3  # search_rounds batches of width 3


def test_restarts_from_structured_gaits_leave_a_local_optimum_for_a_better_basin():
    """DHFD (the rounding) is a one-flip local optimum at 0.5; the best, DF.D at 0, lies three flips away and
    one flip from the jump D..D, a structured gait."""
    problem = make_problem(phases=4)
    base = replace(make_config(phases=4).solver.relaxed, search_width=16, search_flips=1)
    relaxed = program.parse_sequence("DHFD")[None] * 0.9
    stuck = ss.search(problem, relaxed, np.zeros_like(relaxed), replace(base, search_restarts=0), tol=1e-5,
                      solve=Landscape("DF.D", decoy="DHFD"))
    assert stuck.rows[stuck.best]["schedule"] == "DHFD" and stuck.one_flip_optimal
    gaits = [program.sequence_label(g) for g in program.gaits.structured_gaits(problem)]
    assert gaits[:4] == ["DDDD", "D.DD", "DD.D", "D..D"]
    landscape = Landscape("DF.D", decoy="DHFD")
    found = ss.search(problem, relaxed, np.zeros_like(relaxed), replace(base, search_restarts=4), tol=1e-5,
                      solve=landscape)
    labels = [row["schedule"] for row in found.rows]
    assert found.rows[found.best]["schedule"] == "DF.D" and found.one_flip_optimal
    assert len(labels) == len(set(labels))  # a restart never solves a schedule again
    seeds = [row["schedule"] for row in found.rows if row["move"] == "restart"]
    assert 1 <= len(seeds) <= 4 and {row["restart"] for row in found.rows} == set(range(len(seeds) + 1))


def test_the_incumbents_neighbours_stopped_early_are_solved_again_without_the_early_stop():
    """D.DD, the best, stalls under the early stop (it would certify after a plateau): the search certifies
    its neighbour DDDD (cost 1), solves D.DD again with the stop off, moves there and ends one-flip optimal."""
    problem = make_problem(phases=4)
    options = replace(make_config(phases=4).solver.relaxed, search_width=16, search_flips=1, search_restarts=0)
    relaxed = program.parse_sequence("DDDD")[None] * 0.9
    landscape = Landscape("D.DD", stalls=("D.DD",))
    found = ss.search(problem, relaxed, np.zeros_like(relaxed), options, tol=1e-5, solve=landscape)
    moves = [(row["schedule"], row["move"], row["status"]) for row in found.rows]
    assert ("D.DD", "re-solve", "converged") in moves and moves.count(("D.DD", "re-solve", "converged")) == 1
    assert [stop for stop, batch in zip(landscape.early_stops, landscape.batches) if "D.DD" in batch] == [True, False]
    assert found.rows[found.best]["schedule"] == "D.DD" and found.one_flip_optimal
    assert landscape.early_stops.count(False) == 1  # one batch solved again, with the stop off


def test_the_search_stops_at_the_deadline_and_says_the_best_is_not_shown_locally_optimal():
    problem = make_problem(phases=4)
    options = make_config(phases=4).solver.relaxed
    relaxed = program.parse_sequence("D.DD")[None] * 0.9
    found = ss.search(problem, relaxed, np.zeros_like(relaxed), options, tol=1e-5, solve=Landscape("D.DD"),
                      deadline=0.0)
    assert found.cut and found.rows == [] and found.best is None and not found.one_flip_optimal


def test_with_warm_starts_every_move_starts_from_its_centres_plan_and_the_search_ends_where_it_did():
    problem = make_problem(phases=4)
    base = replace(make_config(phases=4).solver.relaxed, search_width=3, search_flips=2, search_rounds=2)
    relaxed = program.parse_sequence("HFH.")[None] * 0.9
    cold, warm = Landscape("D.DD"), Landscape("D.DD")
    found_cold = ss.search(problem, relaxed, np.zeros_like(relaxed), base, tol=1e-5, solve=cold)
    found = ss.search(problem, relaxed, np.zeros_like(relaxed), replace(base, search_warm_start=True), tol=1e-5,
                      solve=warm)
    assert all(starts is None for starts in cold.starts)  # the default: every NLP from its initial guess
    assert warm.starts[0] is None  # the relaxation's candidates have no centre
    labels = [row["schedule"] for row in found.rows]
    for batch, starts in zip(warm.batches[1:], warm.starts[1:]):
        if starts is None:  # a restart's seed, from its initial guess
            assert len(batch) == 1 and found.rows[labels.index(batch[0])]["move"] == "restart"
            continue
        assert len(starts) == len(batch) and len({tuple(s) for s in starts}) == 1  # one centre per batch
        centre = program.sequence_label(np.reshape(starts[0], (4, 2)))  # the stand-in solution: the centre's bits
        assert centre in labels[:labels.index(batch[0])]  # solved before the batch, as its centre
        assert all(np.abs(program.parse_sequence(s) - np.reshape(starts[0], (4, 2))).sum() in (1, 2) for s in batch)
    assert found.rows[found.best]["schedule"] == found_cold.rows[found_cold.best]["schedule"] == "D.DD"


def test_warm_started_cyclic_shifts_keep_their_initial_guess():
    problem = make_problem(task="periodic", phases=4)
    options = replace(make_config(task="periodic", phases=4).solver.relaxed, search_width=16, search_flips=1,
                      search_warm_start=True)
    landscape = Landscape("H.F.")
    relaxed = program.parse_sequence("H.F.")[None] * 0.9
    ss.search(problem, relaxed, np.zeros_like(relaxed), options, tol=1e-5, solve=landscape)
    cold = 0
    for batch, starts in zip(landscape.batches[1:], landscape.starts[1:]):
        if starts is None:  # a restart's seed
            continue
        warm = [np.reshape(start, (4, 2)) for start in starts if start is not None]  # the stand-in's bits
        centre = warm[0] if warm else None
        for label, start in zip(batch, starts):
            if centre is None:  # a batch of shifts only
                assert start is None
                continue
            far = np.abs(program.parse_sequence(label) - centre).sum() > 2  # a cyclic shift, not a flip
            assert (start is None) == far
            cold += far
    assert cold > 0  # shifts were tried, from their initial guesses
