"""The contact homotopy with interior-point Newton stages (``[solver.relaxed] inner = "newton"``, the default).

With contacts relaxed to ``c in [0, 1]`` stage ``s`` of ``S`` solves the relaxed program
(:func:`cheetah_jax.relaxed.second_order.staged.relaxed_program`)

    min  J(z) + w_s sum_j c_j (1 - c_j)    s.t. the program's rows  [and, for "scholtes", products <= tau_s]

by :func:`cheetah_jax.optim.second_order.interior_point.solve` with exact Hessians and banded Newton steps. The weight ``w_s``
rises geometrically from ``penalty_start`` to ``penalty_end`` (as in the first-order homotopy,
:mod:`cheetah_jax.relaxed.first_order.homotopy`); the Scholtes continuation adds the rows of
:func:`~cheetah_jax.relaxed.second_order.staged.scholtes_rows` with ``tau_s`` shrinking geometrically from ``tau_start`` to
``tau_end``. The concave penalty makes the Hessian indefinite while contacts are fractional: the interior
point's inertia correction handles that (as Ipopt does for the Ipopt peer, :mod:`cheetah_jax.solvers.ipopt_relaxed`).

Each stage starts from the previous stage's point and multipliers, the barrier parameter restarted at
``warm_mu`` (the next stage's problem differs, a barrier near zero would stall at the old optimum's active
set). A stage is one compiled call per start, ``threads`` of them at once (:mod:`cheetah_jax.threads`; the starts
are independent); the host loop between stages checks the deadline, so a homotopy the time limit cuts still hands
its latest point to the schedule search (:mod:`cheetah_jax.relaxed.second_order.schedule_search`).

**Starts only while they find new schedules.** The starts run in groups of ``start_group``, every stage of one
group before the next group begins. A start *finds* a schedule when one of its roundings
(:func:`~cheetah_jax.relaxed.second_order.schedule_search.roundings`) is none of an earlier start's; once a group
holds a start that finds nothing, the later groups are not run: the starts have begun to land in the same basins.
On ``configs/translate.toml`` all four starts round to ``H..F``, so the first pair is all that runs. The rule
reads only the starts' results, in start order, so the plan does not depend on ``threads``; and start ``i`` is
the same whatever ``starts`` is (:mod:`cheetah_jax.relaxed.multistart`), so a run that stops after ``k`` starts
returns the plan of ``starts = k``.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cheetah_jax import phases, threads
from cheetah_jax.compilation import compile_once
from cheetah_jax.config import RelaxedOptions
from cheetah_jax.optim.second_order import interior_point
from cheetah_jax.optim.second_order.interior_point import IpOptions
from cheetah_jax.program import Problem
from cheetah_jax.relaxed.second_order import schedule_search, staged
from cheetah_jax.relaxed.second_order.staged import RelaxedParams, StagedProgram


def stage_values(options: RelaxedOptions) -> list[tuple[float, float, float]]:
    """(weight, tau, tolerance) of every stage; tau is inert (1) for the penalty continuation. Every stage but the
    last solves to ``early_stage_tolerance``: its point only starts the next stage."""
    n = options.penalty_stages
    weights = np.geomspace(options.penalty_start, options.penalty_end, n)
    taus = (np.geomspace(options.tau_start, options.tau_end, n) if options.continuation == "scholtes"
            else np.ones(n))
    tolerances = [options.early_stage_tolerance] * (n - 1) + [options.stage_tolerance]
    return [(float(w), float(t), float(tol)) for w, t, tol in zip(weights, taus, tolerances)]


def stage_options(options: RelaxedOptions) -> IpOptions:
    """The stages' interior-point options but their tolerance, which :func:`stage_values` gives per stage."""
    return IpOptions(max_iter=options.stage_iterations, mu_init=options.warm_mu)


def stage_solver(sp: StagedProgram, options: IpOptions):
    """A jitted ``(problem, x (B, n), state (B, ...), weight, tau, tolerance, lower, upper) -> Solution`` (batched
    over B); the tolerance (optimality and constraints) is traced, so every stage runs one compiled program."""
    def one(args, problem, weight, tau, tolerance, lower, upper):
        x, state = args
        return interior_point.solve(sp.nlp, x, RelaxedParams(problem, weight, tau),
                                    options._replace(tol=tolerance, constr_viol_tol=tolerance), start=state,
                                    bounds=(lower, upper))

    def batch(problem, x, state, weight, tau, tolerance, lower, upper):
        return jax.lax.map(lambda args: one(args, problem, weight, tau, tolerance, lower, upper), (x, state))

    return jax.jit(batch)


class HomotopyRun(NamedTuple):
    """The homotopy's last point for every start and how it went (host arrays)."""

    x: np.ndarray  # (B, n) stage-ordered
    contacts: np.ndarray  # (B, *contact_shape) relaxed contacts at the last stage run
    contact_gradient: np.ndarray  # (B, *contact_shape) d/dc of the program's Lagrangian there (no penalty)
    non_integrality: np.ndarray  # (stages run, B) sum c (1 - c) after each stage
    iterations: np.ndarray  # (stages run, B) interior-point iterations
    status: np.ndarray  # (stages run, B) OptimStatus codes
    stages_run: int
    compile_time_s: float
    solve_time_s: float


def warm_state(state, mu: float):
    """A solution's interior-point state, its barrier parameter raised to at least ``mu`` for the next stage."""
    return state._replace(mu=jnp.maximum(state.mu, mu))


def start_groups(n_starts: int, group: int) -> list[range]:
    """The starts' groups in order: ``group`` starts each (the last may be shorter); 0 puts every start in one."""
    size = n_starts if group == 0 else group
    return [range(first, min(first + size, n_starts)) for first in range(0, n_starts, size)]


def finds_new(contacts: np.ndarray, seen: set[bytes]) -> list[bool]:
    """Whether each start (contacts (B, *shape), in start order) has a rounding no earlier start had; ``seen``
    holds the earlier starts' roundings and is updated."""
    found = []
    for c in contacts:
        keys = {schedule_search.canonical(r) for r in schedule_search.roundings(c)}
        found.append(not keys <= seen)
        seen |= keys
    return found


def run(problem: Problem, options: RelaxedOptions, x0: np.ndarray, deadline: float = np.inf) -> HomotopyRun:
    """Every stage from the stage-ordered starts ``x0`` (B, n), group by group while the starts find new schedules
    (module docstring); no stage starts after ``deadline`` (time.time()). The run's arrays hold the starts run."""
    sp = staged.relaxed_program(problem, options.continuation)
    ip = stage_options(options)
    numbers = staged.numeric(problem)
    lower, upper = sp.bounds(problem)  # host arrays: the start is prepared without compiling
    cold = interior_point.cold_start(sp.nlp, ip, (lower, upper))
    one = jnp.asarray(1.0)
    cold_one = jax.tree.map(lambda leaf: np.asarray(leaf)[None], cold)
    compiled, compile_time = compile_once(
        ("newton_homotopy", problem.structure, sp.kind, ip, 1), stage_solver(sp, ip),
        (numbers, np.asarray(x0)[:1], cold_one, one, one, one, lower, upper),
        f"the relaxed interior point for {problem.n_phases} x {problem.knots_per_phase} knots")
    workers = threads.resolve(options.threads)
    groups, seen, started = [], set(), time.perf_counter()
    for members in start_groups(len(x0), options.start_group):
        group = _run_group(sp, compiled, numbers, np.asarray(x0)[members.start:members.stop], cold, options,
                           lower, upper, workers, deadline)
        if not group.stages_run:
            break
        groups.append(group)
        if group.stages_run < options.penalty_stages or not all(finds_new(group.contacts, seen)):
            break
    solve_time = time.perf_counter() - started
    starts_run = sum(len(g.x) for g in groups)
    stages_run = min((g.stages_run for g in groups), default=0)
    phases.record("iterations", solve_time, f"homotopy, {stages_run} stages x {starts_run} of {len(x0)} starts")
    if not groups:  # the deadline came before the first stage: the starts themselves go to the search
        x = np.asarray(x0)
        state = _cold_states(cold, len(x))
        gradient = staged.contact_gradient(sp, numbers, x, state.y, state.lam)
        empty = np.zeros((0, len(x)))
        return HomotopyRun(x, _contacts(sp, x), gradient, empty, empty, empty, 0, compile_time, solve_time)
    gradient = np.concatenate([staged.contact_gradient(sp, numbers, g.x, g.y, g.lam) for g in groups])

    def joined(field):
        return np.concatenate([getattr(g, field) for g in groups])

    def rows(field):
        return np.concatenate([getattr(g, field)[:stages_run] for g in groups], axis=1)

    return HomotopyRun(joined("x"), joined("contacts"), gradient, rows("non_integrality"), rows("iterations"),
                       rows("status"), stages_run=stages_run, compile_time_s=compile_time, solve_time_s=solve_time)


class _Group(NamedTuple):
    """One group of starts after the stages it ran: its points and multipliers, and per stage its record."""

    x: np.ndarray  # (G, n)
    contacts: np.ndarray  # (G, *contact_shape) the relaxed contacts at x
    y: np.ndarray
    lam: np.ndarray
    non_integrality: np.ndarray  # (stages run, G)
    iterations: np.ndarray
    status: np.ndarray
    stages_run: int


def _run_group(sp: StagedProgram, compiled, numbers, x: np.ndarray, cold, options: RelaxedOptions, lower, upper,
               workers: int, deadline: float) -> _Group:
    """Every stage for the starts ``x`` (G, n), each stage's starts ``workers`` at a time, until ``deadline``."""
    state, c = _cold_states(cold, len(x)), _contacts(sp, x)
    non_integrality, iterations, status = [], [], []
    for weight, tau, tolerance in stage_values(options):
        if time.time() > deadline:
            break
        values = (jnp.asarray(weight), jnp.asarray(tau), jnp.asarray(tolerance))

        def solve_start(i, x=x, state=state):
            return jax.block_until_ready(compiled(numbers, x[i:i + 1], _start(state, i), *values, lower, upper))

        per_start = threads.map_calls(solve_start, range(len(x)), workers)
        sol = jax.tree.map(lambda *parts: jnp.concatenate(parts), *per_start)
        x, state = np.asarray(sol.value), warm_state(sol.state, options.warm_mu)
        c = _contacts(sp, x)
        non_integrality.append(np.sum(c * (1 - c), axis=(1, 2)))
        iterations.append(np.asarray(sol.stats.iterations))
        status.append(np.asarray(sol.status))
    rows = lambda values: np.stack(values) if values else np.zeros((0, len(x)))  # noqa: E731
    return _Group(x, c, np.asarray(state.y), np.asarray(state.lam), rows(non_integrality), rows(iterations),
                  rows(status), len(status))


def _cold_states(cold, count: int):
    """The interior point's cold start for ``count`` starts, as a batch."""
    return jax.tree.map(lambda leaf: np.broadcast_to(leaf, (count,) + np.shape(leaf)), cold)


def _start(state, i: int):
    """Start ``i``'s interior-point state, as a batch of one."""
    return jax.tree.map(lambda leaf: leaf[i:i + 1], state)


def _contacts(sp: StagedProgram, x: np.ndarray) -> np.ndarray:
    return np.stack([np.asarray(sp.to_variables(xi).contact) for xi in x])
