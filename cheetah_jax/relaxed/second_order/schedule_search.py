"""Which contact schedules to re-solve with fixed contacts: the relaxation's candidates, then a local search.

**The relaxation's candidates.** The homotopy ends with contacts ``c_b`` per start ``b``, mostly near 0 or 1, and
the multipliers of its rows. The first batch is every start's two roundings, ``r_b = [c_b >= 1/2]`` and the stances
it leans on, ``[c_b > 0.01]`` (a contact a large penalty leaves at 0.07-0.2 is held there by its force row: the
foot carries a little force, and rounding it to swing can be infeasible), then every schedule ``s`` within
``search_flips`` bit flips of a rounding, ranked by the first-order change of the program's
Lagrangian (cost plus rows priced by their multipliers; the homotopy penalty left out) when the contacts move
from ``c_b`` to ``s``,

    Delta(s) = min_b  g_b . (s - c_b),     g_b = d/dc (J + y^T h + lam^T g) at the start's point,

so a flip that the relaxation's prices say would pay comes before one they say would cost; the ``search_width``
first distinct schedules are solved as fixed-contact NLPs (:mod:`cheetah_jax.relaxed.second_order.fixed_contact`), every plan
checked by the verifier.

**The local search** (:func:`search`). The *centre* is the cheapest certified schedule (the incumbent), or while
nothing is certified the least violated one. Its moves are priced by the multipliers of its own fixed-contact
solution (the same first-order change, now in the binary program's terms) and solved cheapest first, in batches
of ``search_width``:

1. every one-flip neighbour of the centre not yet solved (for a periodic task with one contact pair per phase,
   its cyclic shifts too: the same gait started at another phase, not the same program);
2. only when all of those are solved, its two-flip neighbours, at most ``search_rounds`` batches of them in the
   whole search (``search_flips = 1`` leaves them out).

A batch that certifies a cheaper plan (or, with nothing certified, a less violated one) moves the centre, and
the search starts again at step 1 around it. Every NLP starts from its schedule's initial guess, or with
``search_warm_start`` a flip of the centre starts from the centre's plan (the solver pushes it inside the flip's
bounds; a cyclic shift, the whole gait moved, keeps its initial guess). A neighbour of the centre is never passed over for a more distant
schedule, so the search stops only at the deadline (checked between solves) or at a schedule whose every
one-flip neighbour is solved and none certified cheaper: a local optimum over single flips (``one_flip_optimal``
says which), and over two flips where their batches covered every neighbour.

**Restarts from other basins.** A local optimum over single flips can be far from the best schedule (measured on
the quality benchmark's seeded 4 x 6 tasks: in every miss the best was 3-5 flips away, never solved). So once the
search above stops, up to ``search_restarts`` more descents run, each from a *seed* whose basin no descent has
searched yet (no descent centred on it), in the order of :func:`restart_seeds`: a few structured gaits (standing,
pronking, one jump, alternating, bounding), then the homotopy starts' roundings. A restart solves its seed, then
moves as above around its own centre: the cheapest certified schedule it has met (a move solved by an earlier
descent counts too, and is not solved again); with nothing certified once its seed's moves are solved it ends.
The incumbent is the cheapest certified schedule of every descent.

**Solves stopped early, solved again.** The search's solves stop early when their constraint violation stalls
far from zero (``search_stall_window``, :data:`~cheetah_jax.optim.solution.OptimStatus.LOCALLY_INFEASIBLE`); on
the quality benchmark's enumerations that stops about 1 % of schedules that would have certified after a plateau.
So before the search ends, every one-flip neighbour of the incumbent that stopped early is solved again with the
early stop off (move ``re-solve``); if one certifies cheaper, the search descends from it, and so on until the
incumbent has no early-stopped neighbour. ``one_flip_optimal`` counts an early-stopped neighbour as unsolved.

**Cyclic shifts.** A periodic gait can start at any phase, so for a periodic task with one contact pair per
phase every cyclic shift of a rounding is a candidate too, right after the roundings. The shifts are not
equivalent programs (the last phase holds the periodic knot, and the quick 2-phase task is feasible in one
order only), so each is solved.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import time
from typing import Callable, Protocol

import numpy as np

from cheetah_jax import phases, program, threads
from cheetah_jax.config import RelaxedOptions
from cheetah_jax.optim.solution import OptimStatus
from cheetah_jax.program import Problem
from cheetah_jax.program.gaits import structured_gaits
from cheetah_jax.relaxed.second_order import fixed_contact, staged
from cheetah_jax.verify import Verification, verify_variables


def shifts_are_gaits(problem: Problem) -> bool:
    """Whether the cyclic shifts of a schedule are the same gait started at another phase (periodic, per phase)."""
    return problem.task_kind == "periodic" and problem.contact_per == "phase"


def canonical(schedule: np.ndarray) -> bytes:
    """A schedule's key (its 0/1 bytes)."""
    return np.asarray(schedule, np.int8).tobytes()


def flipped(schedule: np.ndarray, flips: int) -> list[np.ndarray]:
    """Every schedule exactly ``flips`` bit flips from ``schedule``, in a fixed order."""
    bits = np.asarray(schedule, float).ravel()
    out = []
    for chosen in itertools.combinations(range(bits.size), flips):
        moved = bits.copy()
        moved[list(chosen)] = 1.0 - moved[list(chosen)]
        out.append(moved.reshape(np.shape(schedule)))
    return out


def cyclic_shifts(schedule: np.ndarray) -> list[np.ndarray]:
    """The schedule started at each later phase."""
    return [np.roll(schedule, shift, axis=0) for shift in range(1, len(schedule))]


def neighbours(problem: Problem, schedule: np.ndarray) -> list[np.ndarray]:
    """The local search's moves around ``schedule``: its one-flip neighbours, and for a periodic gait its cyclic
    shifts."""
    return flipped(schedule, 1) + (cyclic_shifts(schedule) if shifts_are_gaits(problem) else [])


#: The row status of a fixed-contact solve that the early infeasibility test stopped.
STOPPED_EARLY = OptimStatus.LOCALLY_INFEASIBLE.name.lower()


#: A relaxed contact above this is a foot the relaxation leans on: its force row holds it off 0 against the penalty.
LEANING = 0.01


def roundings(relaxed_contacts: np.ndarray) -> list[np.ndarray]:
    """A start's two roundings: ``[c >= 1/2]`` and the stances it leans on, ``[c > LEANING]``."""
    c = np.asarray(relaxed_contacts, float)
    return [(c >= 0.5).astype(float), (c > LEANING).astype(float)]


def ranked(schedules: list[np.ndarray], centre: np.ndarray, gradient: np.ndarray,
           exclude: frozenset | set | dict = frozenset()) -> list[np.ndarray]:
    """The distinct ``schedules`` not in ``exclude`` (by :func:`canonical` key), cheapest predicted change
    ``gradient . (s - centre)`` first (ties in the given order)."""
    scored: dict[bytes, tuple[float, int, np.ndarray]] = {}
    for order, schedule in enumerate(schedules):
        key = canonical(schedule)
        if key not in exclude and key not in scored:
            scored[key] = (float(np.sum(gradient * (schedule - centre))), order, schedule)
    return [schedule for _, _, schedule in sorted(scored.values(), key=lambda item: item[:2])]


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
        for rounded in roundings(c):
            for shifted in cyclic_shifts(rounded) if shifts else ():
                key = canonical(shifted)
                if key not in exclude and key not in scored:
                    scored[key] = (-1e300, shifted)
            for k in range(min(flips, n_bits) + 1):
                for schedule in flipped(rounded, k):
                    change = -np.inf if k == 0 else float(np.sum(g * (schedule - c)))
                    key = canonical(schedule)
                    if key in exclude:
                        continue
                    if key not in scored or change < scored[key][0]:
                        scored[key] = (change, schedule)
    ranked_ = sorted(scored.items(), key=lambda item: (item[1][0], item[0]))
    return np.array([schedule for _, (_, schedule) in ranked_[:width]]).reshape((-1,) + problem.contact_shape)


def restart_seeds(problem: Problem, relaxed_contacts: np.ndarray) -> list[np.ndarray]:
    """Where the restarts of the local search begin, in order: :func:`structured_gaits`, then every homotopy
    start's rounding ``[c_b >= 1/2]`` (distinct, in start order)."""
    relaxed = np.asarray(relaxed_contacts, float).reshape((-1,) + problem.contact_shape)
    seeds: dict[bytes, np.ndarray] = {}
    for seed in structured_gaits(problem) + [(c >= 0.5).astype(float) for c in relaxed]:
        seeds.setdefault(canonical(seed), seed)
    return list(seeds.values())


@dataclasses.dataclass
class Solved:
    """One schedule's fixed-contact solve: its row, plan, verdict and the prices of its contacts.

    ``prices()`` is ``d/dc (J + y^T h + lam^T g)`` at its solution (computed when first asked for)."""

    row: dict
    plan: program.Variables
    check: Verification
    prices: Callable[[], np.ndarray]
    x: np.ndarray | None = None  # the solution, stage-ordered (a warm start for the moves around it)


class BatchSolver(Protocol):
    """Solves a batch of schedules (W, *contact_shape) until a deadline, schedule ``i`` from ``starts[i]`` (a
    stage-ordered point) or, when that or ``starts`` is None, its initial guess, with its early infeasibility stop
    unless ``early_stop`` is False; one :class:`Solved` per schedule it started (a prefix of the batch, shorter
    when the deadline came first)."""

    def __call__(self, batch: np.ndarray, deadline: float, starts: list | None = None,
                 early_stop: bool = True) -> list[Solved]: ...


@dataclasses.dataclass
class FixedContactSolves:
    """The fixed-contact interior point on one task's schedules, one schedule per compiled call (``threads`` of
    them at once), every plan verified at ``tol``; keeps the seconds spent compiling, solving and verifying."""

    problem: Problem
    options: RelaxedOptions
    tol: float
    relaxed_region: np.ndarray | None = None  # the relaxation's region bits (contact shape + (R,)), or None
    compile_time_s: float = 0.0
    solve_time_s: float = 0.0
    verify_time_s: float = 0.0

    @functools.cached_property
    def bounds(self) -> tuple[program.Variables, program.Variables]:
        """The task's ``variable_bounds``, once per search (tens of ms: the tightening runs on the host)."""
        return program.variable_bounds(self.problem)

    def __call__(self, batch: np.ndarray, deadline: float, starts: list | None = None,
                 early_stop: bool = True) -> list[Solved]:
        """Each schedule on its first ``search_stones`` stone choices
        (:func:`~cheetah_jax.program.nearest_stones.stone_choices`), the next one solved only while none certified."""
        fixed = staged.fixed_program(self.problem)
        window = self.options.search_stall_window if early_stop else 0
        ip = fixed_contact.FIXED_CONTACT_OPTIONS._replace(max_iter=self.options.search_iterations, stall_window=window)
        stones = [program.nearest_stones.stone_choices(self.problem, schedule, self.relaxed_region, bounds=self.bounds)
                  [:self.options.search_stones] for schedule in batch]
        out: list[Solved | None] = [None] * len(batch)
        verified_before = self.verify_time_s
        for attempt in range(max(map(len, stones))):
            pending = [i for i, solved in enumerate(out) if attempt < len(stones[i])
                       and (attempt == 0 or (solved is not None and not solved.check.ok))]
            footholds = [stones[i][attempt] for i in pending]
            x0 = None if starts is None or attempt else np.stack([
                fixed.to_x(program.initial_guess(self.problem, schedule)) if start is None else np.asarray(start, float)
                for schedule, start in zip(footholds, starts)])
            if footholds:
                self._solve(fixed, ip, batch, pending, footholds, x0, deadline, out)
        solved = list(itertools.takewhile(lambda result: result is not None, out))
        phases.record("verification", self.verify_time_s - verified_before, f"{len(solved)} schedules' plans")
        return solved

    def _solve(self, fixed, ip, batch, pending, footholds, x0, deadline, out) -> None:
        run = fixed_contact.solve_until(fixed, self.problem, footholds, deadline, chunk=1, options=ip, x0=x0,
                                        phase="search", bounds=[self.bounds] * len(footholds),
                                        threads=threads.resolve(self.options.threads))
        self.compile_time_s += run.compile_time_s
        self.solve_time_s += run.solve_time_s
        started = time.perf_counter()
        for index, result, i in run.rows():
            check = verify_variables(self.problem, result.variables[i], self.tol)
            row = {"schedule": program.sequence_label(batch[pending[index]]),
                   "footholds": program.footholds.label(self.problem, footholds[index]),
                   "status": OptimStatus(int(result.status[i])).name.lower(),
                   "iterations": int(result.iterations[i]), "objective": float(result.cost[i]),
                   "verified": check.ok, "max_violation": check.max_violation, "failed_groups": check.failed_groups}
            out[pending[index]] = Solved(row, result.variables[i], check,
                                         self._prices(fixed, result, i, batch[pending[index]]),
                                         np.asarray(result.solution.value)[i])
        self.verify_time_s += time.perf_counter() - started

    def _prices(self, fixed, result, i, schedule) -> Callable[[], np.ndarray]:
        def prices():
            sol = result.solution
            return staged.contact_gradient(fixed, self.problem, np.asarray(sol.value)[i][None],
                                           np.asarray(sol.state.y)[i][None], np.asarray(sol.state.lam)[i][None],
                                           contact=schedule[None])[0]
        return prices


@dataclasses.dataclass
class SearchResult:
    """Every schedule solved, in order: its row (schedule, round, move, status, cost, verdict, ``done_s``: the
    search's seconds, less compiling, when its batch ended), plan and verification; the best certified row; whether
    every one-flip neighbour of that row's schedule was solved."""

    rows: list[dict]
    plans: list[program.Variables]
    checks: list[Verification]
    best: int | None  # index of the cheapest certified plan
    cut: bool  # the deadline stopped the search
    one_flip_optimal: bool  # every one-flip neighbour of the best schedule solved, none certified cheaper
    compile_time_s: float
    solve_time_s: float
    verify_time_s: float


def search(problem: Problem, relaxed_contacts: np.ndarray, gradient: np.ndarray, options: RelaxedOptions,
           tol: float, deadline: float = np.inf, solve: BatchSolver | None = None) -> SearchResult:
    """The relaxation's candidates from its contacts (B, *shape) and their contact gradient, the local search
    around the best certified schedule, then up to ``search_restarts`` descents from other basins (see the
    module docstring); ``solve`` (default :class:`FixedContactSolves`) solves each batch."""
    solve = FixedContactSolves(problem, options, tol) if solve is None else solve
    started = time.perf_counter()
    rows, schedules, plans, checks, prices, points = [], [], [], [], [], []
    solved: dict[bytes, int] = {}
    cut = False
    centre_prices: dict[int, np.ndarray] = {}
    two_flip_rounds, round_ = 0, 0

    def run(batch, move: str, restart: int, starts: list | None = None, early_stop: bool = True) -> list[int]:
        """Solve ``batch`` (unless the deadline has passed); the indices of its rows."""
        nonlocal cut
        if time.time() > deadline:
            cut = True
            return []
        results = solve(np.asarray(batch), deadline, starts, early_stop=early_stop)
        cut = cut or len(results) < len(batch)
        done_s = time.perf_counter() - started - getattr(solve, "compile_time_s", 0.0)  # compiling is not solving
        for schedule, result in zip(batch, results):
            solved[canonical(schedule)] = len(rows)
            rows.append({"round": round_, "move": move, "restart": restart, **result.row, "done_s": done_s})
            schedules.append(np.asarray(schedule, float))
            plans.append(result.plan)
            checks.append(result.check)
            prices.append(result.prices)
            points.append(result.x)
        return list(range(len(rows) - len(results), len(rows)))

    def cheapest(pool) -> int | None:
        """The cheapest certified row of ``pool`` (the first of equals), or None."""
        return min((i for i in pool if checks[i].ok), key=lambda i: (rows[i]["objective"], i), default=None)

    def descend(pool: set[int], restart: int) -> None:
        """One-flip (then two-flip) moves around the centre until none is left or the deadline; the centre is the
        cheapest certified schedule met so far (solved in this descent, or found solved among the centre's moves:
        they join ``pool``). With none certified, the main search (restart 0) centres on the least violated
        schedule and a restart on its seed until the seed's first batch of moves is solved, then ends."""
        nonlocal two_flip_rounds, round_
        seed = min(pool)

        def centre_of() -> int | None:
            found = cheapest(pool)
            if found is not None or restart > 0:
                return seed if found is None and seed_open else found
            return min(pool, key=lambda i: (checks[i].max_violation, i))

        seed_open = True
        centre = centre_of()
        while not cut and centre is not None:
            schedule = schedules[centre]
            near = neighbours(problem, schedule)
            pool |= {solved[canonical(s)] for s in near if canonical(s) in solved}
            if centre_of() != centre:  # a schedule another descent solved is cheaper: move there first
                centre = centre_of()
                continue
            if centre not in centre_prices:
                centre_prices[centre] = np.asarray(prices[centre](), float).reshape(schedule.shape)
            g = centre_prices[centre]
            batch, move = ranked(near, schedule, g, solved), "one-flip"
            if not batch and options.search_flips >= 2 and two_flip_rounds < options.search_rounds:
                batch, move = ranked(flipped(schedule, 2), schedule, g, solved), "two-flip"
                two_flip_rounds += bool(batch)
            if not batch:
                break
            batch = batch[:options.search_width]
            starts = [points[centre] if np.abs(s - schedule).sum() <= 2 else None for s in batch]  # not shifts
            pool |= set(run(batch, move, restart, starts if options.search_warm_start else None))
            round_ += 1
            seed_open = seed_open and centre != seed
            centre = centre_of()

    first = run(candidates(problem, relaxed_contacts, gradient, options.search_flips, options.search_width),
                "relaxation", 0)
    round_ += 1
    if first:
        descend(set(first), 0)
    restarts = 0
    for seed in restart_seeds(problem, relaxed_contacts):
        key = canonical(seed)
        if cut or restarts == options.search_restarts:
            break
        if key in solved and solved[key] in centre_prices:  # its basin was searched already
            continue
        restarts += 1
        if key not in solved:
            run([seed], "restart", restarts)
        if key in solved:
            descend({solved[key]}, restarts)

    def stopped_early(schedule) -> bool:
        return canonical(schedule) in solved and rows[solved[canonical(schedule)]]["status"] == STOPPED_EARLY

    best = cheapest(range(len(rows)))
    while best is not None and not cut:
        stopped = [s for s in neighbours(problem, schedules[best]) if stopped_early(s)]
        if not stopped:
            break
        descend(set(run(stopped, "re-solve", restarts, early_stop=False)) | {best}, restarts)
        best = cheapest(range(len(rows)))
    optimal = best is not None and all(
        canonical(s) in solved and not stopped_early(s)
        and not (checks[solved[canonical(s)]].ok and rows[solved[canonical(s)]]["objective"] < rows[best]["objective"])
        for s in flipped(schedules[best], 1))
    times = [getattr(solve, name, 0.0) for name in ("compile_time_s", "solve_time_s", "verify_time_s")]
    return SearchResult(rows, plans, checks, best, cut, optimal, *times)
