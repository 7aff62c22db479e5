"""The stage-ordered programs (fixed and relaxed contacts, traced task numbers) and the schedule search's
candidates (roundings, multiplier-priced flips, cyclic shifts). Host-side and small: no interior-point solve."""

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from cheetah_jax import program  # noqa: E402
from cheetah_jax.relaxed import schedule_search as ss  # noqa: E402
from cheetah_jax.relaxed import staged  # noqa: E402

from conftest import make_problem  # noqa: E402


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


def test_scholtes_rows_vanish_on_binary_plans_and_cut_fractional_contacts():
    problem = make_problem()
    guess = program.initial_guess(problem, program.parse_sequence("DH"))  # stance feet on the ground
    guess = guess._replace(foot_vel=np.zeros_like(guess.foot_vel))  # and still; swinging feet carry no force
    assert np.max(np.abs(np.asarray(staged.scholtes_rows(problem, guess, 0.0)))) <= 1e-12
    stance = guess._replace(contact=np.full(problem.contact_shape, 0.5))
    assert np.max(np.asarray(staged.scholtes_rows(problem, stance, 0.0))) > 1e-3  # a half contact that pushes


def test_candidates_start_with_the_roundings_then_the_flips_the_multipliers_price_cheapest():
    problem = make_problem()  # 2 phases: 4 contact bits
    relaxed = np.array([[[0.9, 0.2], [0.6, 0.0]]])  # rounds to [[1, 0], [1, 0]] = "FF"
    gradient = np.zeros_like(relaxed)
    gradient[0, 1, 1] = -1.0  # raising the hind contact of phase 2 would lower the Lagrangian
    gradient[0, 0, 1] = +1.0  # raising the hind contact of phase 1 would raise it
    batch = ss.candidates(problem, relaxed, gradient, flips=1, width=5)
    labels = [program.sequence_label(s) for s in batch]
    assert labels[0] == "FF" and labels[1] == "FD" and labels[-1] == "DF" and len(labels) == 5
    assert ss.candidates(problem, relaxed, gradient, flips=0, width=5).shape == (1, 2, 2)
    solved = {ss.canonical(s) for s in batch[:2]}
    rest = ss.candidates(problem, relaxed, gradient, flips=1, width=5, exclude=solved)
    assert [program.sequence_label(s) for s in rest] == labels[2:]


def test_a_periodic_roundings_cyclic_shifts_come_right_after_it():
    periodic, translate = make_problem(task="periodic", phases=4), make_problem(phases=4)
    bound = program.parse_sequence("H.F.")
    assert ss.shifts_are_gaits(periodic) and not ss.shifts_are_gaits(translate)
    batch = ss.candidates(periodic, bound[None], np.zeros((1, 4, 2)), flips=1, width=4)
    assert [program.sequence_label(s) for s in batch[:1]] == ["H.F."]
    assert sorted(program.sequence_label(s) for s in batch[1:4]) == [".F.H", ".H.F", "F.H."]
    assert len(ss.candidates(translate, bound[None], np.zeros((1, 4, 2)), flips=0, width=4)) == 1
