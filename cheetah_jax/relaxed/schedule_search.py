"""Which contact schedules to re-solve with fixed contacts, chosen by the relaxed solution.

The homotopy ends with contacts ``c_b`` per start ``b``, mostly near 0 or 1, and the multipliers of its rows.
The candidates are every start's rounding ``r_b = [c_b >= 1/2]``, then every schedule ``s`` within ``flips`` bit
flips of a rounding, ranked by the first-order change of the program's Lagrangian (cost plus rows priced by
their multipliers; the homotopy penalty left out) when the contacts move from ``c_b`` to ``s``,

    Delta(s) = min_b  g_b . (s - c_b),     g_b = d/dc (J + y^T h + lam^T g) at the start's point,

so a flip that the relaxation's prices say would pay comes before one they say would cost (the bits near 1/2
cost little to flip either way). The ``width`` first distinct schedules are solved as one batch of fixed-contact
NLPs (:mod:`cheetah_jax.relaxed.fixed_contact`), every plan checked by the verifier.

**Rounds** (:func:`search`). When a round certifies a cheaper plan, the next round re-prices the flips of that
plan's schedule with the multipliers of its own fixed-contact solution (the same first-order change, now in the
binary program's terms) and solves the ``width`` cheapest not yet solved. While nothing is certified, the next
round starts from the least violated schedule instead, as long as the violation falls. The search stops after
``search_rounds`` rounds, when a round improves neither, or at the deadline (checked between solves).

**Cyclic shifts.** A periodic gait can start at any phase, so for a periodic task with one contact pair per
phase every cyclic shift of a rounding is a candidate too, right after the roundings. The shifts are not
equivalent programs (the last phase holds the periodic knot, and the quick 2-phase task is feasible in one
order only), so each is solved.
"""

from __future__ import annotations

import dataclasses
import itertools
import time

import numpy as np

from cheetah_jax import program
from cheetah_jax.config import RelaxedOptions
from cheetah_jax.optim.solution import OptimStatus
from cheetah_jax.program import Problem
from cheetah_jax.relaxed import fixed_contact, staged
from cheetah_jax.verify import Verification, verify_variables


def shifts_are_gaits(problem: Problem) -> bool:
    """Whether the cyclic shifts of a schedule are the same gait started at another phase (periodic, per phase)."""
    return problem.task_kind == "periodic" and problem.contact_per == "phase"


def canonical(schedule: np.ndarray) -> bytes:
    """A schedule's key (its 0/1 bytes)."""
    return np.asarray(schedule, np.int8).tobytes()


def candidates(problem: Problem, relaxed_contacts: np.ndarray, gradient: np.ndarray, flips: int, width: int,
               exclude=frozenset()) -> np.ndarray:
    """Up to ``width`` distinct schedules (W, *contact_shape): every start's rounding, then the flips of at most
    ``flips`` bits of a rounding, cheapest predicted change first (see the module docstring); schedules whose
    :func:`canonical` key is in ``exclude`` (already solved) are left out. May be empty."""
    relaxed = np.asarray(relaxed_contacts, float).reshape((-1,) + problem.contact_shape)
    gradient = np.asarray(gradient, float).reshape(relaxed.shape)
    n_bits = relaxed[0].size
    shifts = shifts_are_gaits(problem)
    scored: dict[bytes, tuple[float, np.ndarray]] = {}
    for c, g in zip(relaxed, gradient):
        rounded = (c >= 0.5).astype(float)
        for shift in range(1, len(rounded)) if shifts else ():
            shifted = np.roll(rounded, shift, axis=0)
            key = canonical(shifted)
            if key not in exclude and key not in scored:
                scored[key] = (-1e300, shifted)
        for k in range(min(flips, n_bits) + 1):
            for bits in itertools.combinations(range(n_bits), k):
                schedule = rounded.copy().ravel()
                schedule[list(bits)] = 1.0 - schedule[list(bits)]
                schedule = schedule.reshape(problem.contact_shape)
                change = -np.inf if k == 0 else float(np.sum(g * (schedule - c)))
                key = canonical(schedule)
                if key in exclude:
                    continue
                if key not in scored or change < scored[key][0]:
                    scored[key] = (change, schedule)
    ranked = sorted(scored.items(), key=lambda item: (item[1][0], item[0]))
    return np.array([schedule for _, (_, schedule) in ranked[:width]]).reshape((-1,) + problem.contact_shape)


@dataclasses.dataclass
class SearchResult:
    """Every schedule solved, in order: its row (schedule, round, status, cost, verdict), plan and verification."""

    rows: list[dict]
    plans: list[program.Variables]
    checks: list[Verification]
    best: int | None  # index of the cheapest certified plan
    cut: bool  # the deadline stopped the search
    compile_time_s: float
    solve_time_s: float
    verify_time_s: float


def search(problem: Problem, relaxed_contacts: np.ndarray, gradient: np.ndarray, options: RelaxedOptions,
           tol: float, deadline: float = np.inf) -> SearchResult:
    """The rounds of fixed-contact solves from the relaxed contacts (B, *shape) and their contact gradient."""
    fixed = staged.fixed_program(problem)
    ip = fixed_contact.FIXED_CONTACT_OPTIONS._replace(max_iter=options.search_iterations)
    out = SearchResult([], [], [], None, False, 0.0, 0.0, 0.0)
    solved: set[bytes] = set()
    least_violation = np.inf
    for round_ in range(options.search_rounds):
        batch = candidates(problem, relaxed_contacts, gradient, options.search_flips, options.search_width, solved)
        if len(batch) == 0:
            break
        if time.time() > deadline:
            out.cut = True
            break
        footholds = [program.footholds.with_nearest_regions(problem, schedule) for schedule in batch]
        run = fixed_contact.solve_until(fixed, problem, footholds, deadline, chunk=1, options=ip)
        out.compile_time_s += run.compile_time_s
        out.solve_time_s += run.solve_time_s
        out.cut = out.cut or any(result is None for result in run.results)
        started, improved, closest = time.perf_counter(), None, None
        for index, result, i in run.rows():
            solved.add(canonical(batch[index]))
            check = verify_variables(problem, result.variables[i], tol)
            out.rows.append({"round": round_, "schedule": program.sequence_label(batch[index]),
                             "status": OptimStatus(int(result.status[i])).name.lower(),
                             "iterations": int(result.iterations[i]), "objective": float(result.cost[i]),
                             "verified": check.ok, "max_violation": check.max_violation,
                             "failed_groups": check.failed_groups})
            out.plans.append(result.variables[i])
            out.checks.append(check)
            if check.ok and (out.best is None or result.cost[i] < out.rows[out.best]["objective"]):
                out.best, improved = len(out.rows) - 1, (result.solution, i, batch[index])
            if not check.ok and (closest is None or check.max_violation < closest[0]):
                closest = (check.max_violation, result.solution, i, batch[index])
        out.verify_time_s += time.perf_counter() - started
        if improved is None and out.best is None and closest is not None and closest[0] < least_violation:
            least_violation, improved = closest[0], closest[1:]  # nothing certified yet: go on from the closest
        if improved is None:
            break
        solution, i, schedule = improved
        relaxed_contacts = schedule[None]
        gradient = staged.contact_gradient(fixed, problem, np.asarray(solution.value[i])[None],
                                           np.asarray(solution.state.y[i])[None],
                                           np.asarray(solution.state.lam[i])[None], contact=schedule[None])
    return out
