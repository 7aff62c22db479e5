"""The planning program with its contacts pinned, solved by the JAX interior point, many schedules at once.

For a 0/1 contact schedule ``s`` the continuous program is the one :func:`cheetah_jax.solvers.nlp.solve_fixed_contacts`
hands to Ipopt: ``min J(z)`` over the program's rows and :func:`~cheetah_jax.program.variable_bounds`, with the
contact entries fixed to ``s`` and started from ``initial_guess(problem, s)`` (or a given point). The program is
:func:`cheetah_jax.relaxed.second_order.staged.fixed_program`: stage-ordered variables, the contacts and the task's numbers
parameters, so one compiled solver serves every schedule and every task of one structure.

**Pinned rows become bounds.** A schedule may carry foothold regions (:mod:`cheetah_jax.program.footholds`):
its region bits are variables pinned by their bounds. With the contacts fixed, the big-M rows
``+-Pdot / M_v <= 1 - c`` and ``+-F / M_f <= c`` say ``|Pdot| <= M_v (1 - c)`` and ``|F| <= M_f c``, and on flat
ground (height ``h0``) the gap and terrain rows say ``h0 <= P_y <= h0 + M_h (1 - c)`` (on a foothold region:
``P_y = h_r`` and ``a_r <= P_x <= b_r`` in stance, :func:`~cheetah_jax.program.stance_foot_bounds`). These are applied as variable bounds too
(:func:`schedule_bounds`), so a stance foot's velocity and height and a swinging foot's force are fixed
variables rather than pairs of inequality rows with no interior (where an interior point's multipliers
diverge). The rows stay in the program; the feasible set is unchanged. A batch of schedules is one compiled
call (one schedule after another inside it: see :func:`batch_solver`).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from cheetah_jax import phases, program
from cheetah_jax.compilation import compile_once
from cheetah_jax.optim.second_order import interior_point
from cheetah_jax.optim.second_order.interior_point import IpOptions
from cheetah_jax.optim.solution import OptimStatus, Solution
from cheetah_jax.program import Problem
from cheetah_jax.relaxed.second_order import staged
from cheetah_jax.relaxed.second_order.staged import FixedParams, StagedProgram
from cheetah_jax.threads import map_calls
from cheetah_jax.verify import DEFAULT_TOL, Verification, verify_variables

#: Interior-point options for these NLPs: Ipopt's defaults but mu_init = 1 (Ipopt: 0.1). Measured on
#: configs/translate.toml (results/newton): with 1.0 every sequence Ipopt certified is certified at Ipopt's cost
#: (within 1e-7) in fewer iterations; with 0.1 two of them end in another local optimum 2-3 % dearer.
FIXED_CONTACT_OPTIONS = IpOptions(mu_init=1.0)

#: The interior-point options a compiled fixed-contact solver takes as its last argument (traced) rather than as
#: part of its program: one compiled solver serves every iteration limit and stall window (on or off).
TRACED_OPTIONS = ("max_iter", "stall_window")


def traced_options(options: IpOptions) -> np.ndarray:
    """The values of :data:`TRACED_OPTIONS` in ``options``: the last argument of :func:`batch_solver`."""
    return np.array([getattr(options, name) for name in TRACED_OPTIONS])


def fixed_contact_program(problem: Problem) -> StagedProgram:
    """The stage-ordered fixed-contact NLP of ``problem``'s structure (cached per structure)."""
    return staged.fixed_program(problem)


def schedule_bounds(fcp: StagedProgram, problem: Problem, schedule,
                    bounds: tuple[program.Variables, program.Variables] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Stage-ordered bounds of one schedule: ``bounds`` (default ``variable_bounds``) and the rows that pin
    variables (see above)."""
    lower, upper = program.with_fixed_contacts(*(program.variable_bounds(problem) if bounds is None else bounds),
                                               schedule)
    lower, upper = program.stance_foot_bounds(problem, lower, upper, schedule)
    c = program.contact_per_knot(problem, lower.contact)[..., None]  # (N+1, 2, 1)
    speed, force = float(problem.big_m_velocity) * (1.0 - c), float(problem.big_m_force) * c
    lower = lower._replace(foot_vel=np.maximum(lower.foot_vel, -speed), force=np.maximum(lower.force, -force))
    upper = upper._replace(foot_vel=np.minimum(upper.foot_vel, speed), force=np.minimum(upper.force, force))
    return fcp.to_x(lower), fcp.to_x(upper)


def batch_solver(fcp: StagedProgram, options: IpOptions = FIXED_CONTACT_OPTIONS, lanes: int | None = 1):
    """A jitted ``(problems, x0, contacts, lower, upper, traced) -> Solution``, every argument but the last
    batched (B, ...) (the problems too: :func:`~cheetah_jax.relaxed.second_order.staged.stack_problems`); one
    compile per B and structure. ``traced`` (:func:`traced_options`) replaces ``options``' iteration limit and
    stall window: one compiled program serves every limit (the search's, the enumeration's, a fixed schedule's)
    with the early infeasibility test on or off.

    ``lanes`` schedules are solved side by side by ``vmap`` and the groups one after another (``lax.map``);
    ``lanes=None`` vmaps the whole batch. A vmapped while loop runs until its slowest member stops, and on
    CPU the lanes do not share work, so one lane (a loop over schedules inside the compiled call) is fastest
    there; wider lanes are for accelerators.
    """
    def one(args, traced):
        problem, x0, contact, lower, upper = args
        chosen = options._replace(**{name: traced[i] for i, name in enumerate(TRACED_OPTIONS)})
        return interior_point.solve(fcp.nlp, x0, FixedParams(problem, contact), chosen, bounds=(lower, upper))

    if lanes is None:
        return jax.jit(lambda *args: jax.vmap(lambda *batched: one(batched, args[-1]))(*args[:-1]))
    return jax.jit(lambda *args: jax.lax.map(lambda batched: one(batched, args[-1]), args[:-1], batch_size=lanes))


def _initial_points(fcp: StagedProgram, tasks: list[Problem], schedules) -> np.ndarray:
    """``initial_guess(problem, s)`` of every task and schedule, stage-ordered, (B, n)."""
    return np.stack([fcp.to_x(program.initial_guess(p, s)) for p, s in zip(tasks, schedules)])


def _per_schedule(problems: Problem | Sequence[Problem], count: int) -> list[Problem]:
    return [problems] * count if isinstance(problems, Problem) else list(problems)


def task_bounds(tasks: list[Problem]) -> list[tuple[program.Variables, program.Variables]]:
    """``variable_bounds`` of each task, computed once per distinct task object (it takes tens of ms: the
    tightening runs per knot on the host)."""
    computed: dict[int, tuple[program.Variables, program.Variables]] = {}
    for task in tasks:
        if id(task) not in computed:
            computed[id(task)] = program.variable_bounds(task)
    return [computed[id(task)] for task in tasks]


def batch_inputs(fcp: StagedProgram, problems: Problem | Sequence[Problem], schedules, x0=None,
                 options: IpOptions = FIXED_CONTACT_OPTIONS, bounds=None) -> tuple[object, ...]:
    """The arguments of :func:`batch_solver` for ``schedules`` (B, *contact_shape) of one task, or of one task
    each; ``x0`` (B, n) stage-ordered starts, default ``initial_guess(problem, s)``; ``options``' traced values;
    ``bounds`` each schedule's task's ``variable_bounds`` (default :func:`task_bounds`)."""
    tasks = _per_schedule(problems, len(schedules))
    bounds = task_bounds(tasks) if bounds is None else bounds
    bounds = [schedule_bounds(fcp, p, s, b) for p, s, b in zip(tasks, schedules, bounds)]
    x0 = _initial_points(fcp, tasks, schedules) if x0 is None else x0
    contacts, _ = program.footholds.split(schedules, fcp.example.n_regions)
    return (staged.stack_problems(tasks), jnp.asarray(x0), jnp.asarray(contacts),
            jnp.asarray(np.stack([lo for lo, _ in bounds])), jnp.asarray(np.stack([hi for _, hi in bounds])),
            traced_options(options))


@dataclasses.dataclass(frozen=True)
class FixedContactResult:
    """Per schedule (host arrays): the plan's variables, its cost, the interior point's verdict."""

    schedules: np.ndarray  # (B, *contact_shape)
    variables: list[program.Variables]
    cost: np.ndarray  # (B,)
    status: np.ndarray  # (B,) OptimStatus codes
    iterations: np.ndarray  # (B,)
    violation: np.ndarray  # (B,) largest violation of h = 0, g <= 0
    solution: Solution  # the raw batched solution (multipliers in .state for warm starts)

    @property
    def converged(self) -> np.ndarray:
        return self.status == OptimStatus.CONVERGED


def solve_schedules(fcp: StagedProgram, problems: Problem | Sequence[Problem], schedules, solver=None,
                    options: IpOptions = FIXED_CONTACT_OPTIONS, x0=None, bounds=None) -> FixedContactResult:
    """Solve every schedule (B, *contact_shape) in one batched call, from ``x0`` or its initial guess
    (``bounds``: as :func:`batch_inputs` takes them)."""
    schedules = np.asarray(schedules, float).reshape((-1,) + fcp.layout.shapes.contact)
    solver = batch_solver(fcp, options) if solver is None else solver
    inputs = batch_inputs(fcp, problems, schedules, x0, options, bounds)
    sol = jax.block_until_ready(solver(*inputs))
    contacts = np.asarray(inputs[2])
    x = np.asarray(sol.value)
    return FixedContactResult(
        schedules=schedules, variables=[fcp.to_variables(x[i], contacts[i]) for i in range(len(schedules))],
        cost=np.asarray(sol.objective), status=np.asarray(sol.status), iterations=np.asarray(sol.stats.iterations),
        violation=np.asarray(sol.stats.violation), solution=sol)


def certify(problems: Problem | Sequence[Problem], result: FixedContactResult,
            tol: float = DEFAULT_TOL) -> list[Verification]:
    """The verifier's verdict on every schedule's plan against the binary-contact program of its task."""
    tasks = _per_schedule(problems, len(result.variables))
    return [verify_variables(p, v, tol) for p, v in zip(tasks, result.variables)]


@dataclasses.dataclass(frozen=True)
class ChunkedSolve:
    """Schedules solved in fixed-size compiled batches until a deadline.

    ``results[i]`` is the result of chunk ``i`` (None for a chunk the deadline left unstarted); one compile serves
    every chunk (the last is padded with copies of its final schedule, whose results are dropped).
    """

    chunk: int
    results: list[FixedContactResult | None]
    compile_time_s: float
    solve_time_s: float

    def rows(self):
        """``(index, result, i)`` for every schedule solved: its index in the input and its place in ``result``."""
        for c, result in enumerate(self.results):
            if result is not None:
                for i in range(len(result.cost)):
                    yield c * self.chunk + i, result, i


def compiled_batch_solver(fcp: StagedProgram, chunk: int, options: IpOptions) -> tuple[object, float]:
    """:func:`batch_solver` compiled for batches of ``chunk``, cached per structure, chunk and options but the
    traced ones (:data:`TRACED_OPTIONS`); returns it and the compile seconds (0 when cached)."""
    example = fcp.example
    inputs = batch_inputs(fcp, example, [np.ones(example.contact_shape)] * chunk)
    options = options._replace(**dict.fromkeys(TRACED_OPTIONS, 0))  # placeholders: each call passes its values
    return compile_once(("fixed_contact", fcp.structure, chunk, options), batch_solver(fcp, options), inputs,
                        f"the fixed-contact interior point for {example.n_phases} x {example.knots_per_phase} "
                        f"knots, batch {chunk}")


def solve_until(fcp: StagedProgram, problems: Problem | Sequence[Problem], schedules, deadline: float,
                chunk: int = 64, options: IpOptions = FIXED_CONTACT_OPTIONS, progress=None, x0=None,
                phase: str = "iterations", bounds=None, threads: int = 1) -> ChunkedSolve:
    """Solve ``schedules`` (of one task, or one task each) in compiled batches of ``chunk``, up to ``threads``
    batches at once (:mod:`cheetah_jax.threads`), from ``x0`` (B, n) or the initial guesses; no batch starts after
    ``deadline`` (``time.time()``). The solves' seconds are recorded as ``phase`` (:mod:`cheetah_jax.phases`).
    A batch is cut to ``ceil(len(schedules) / threads)`` so that every thread gets one: a vmapped batch solves
    no faster per schedule than single solves (64 schedules of a 3 x 6 task: 1.46 s in one batch of 64, 0.74-0.79 s
    in batches of 1 to 32 on both cores).

    A batch runs to its end once started (its iteration limit ``options.max_iter`` bounds it), so the deadline
    is kept to within one batch's time. ``progress(done, total)`` is called after each batch. ``bounds``: as
    :func:`batch_inputs` takes them, for every schedule (default :func:`task_bounds`, once for all batches).
    """
    schedules = np.asarray(schedules, float).reshape((-1,) + fcp.layout.shapes.contact)
    tasks = _per_schedule(problems, len(schedules))
    bounds = task_bounds(tasks) if bounds is None else bounds
    x0 = _initial_points(fcp, tasks, schedules) if x0 is None else x0
    chunk = max(1, min(chunk, -(-len(schedules) // max(1, threads))))  # enough batches for every thread
    compiled, compile_time = compiled_batch_solver(fcp, chunk, options)
    done, lock = {"schedules": 0}, threading.Lock()

    def solve_batch(first: int) -> FixedContactResult | None:
        if time.time() > deadline:
            return None
        # The last batch is filled up with copies of the last schedule: one compiled size for every batch.
        rows = np.minimum(np.arange(first, first + chunk), len(schedules) - 1)
        result = solve_schedules(fcp, [tasks[i] for i in rows], schedules[rows], compiled, options, x0[rows],
                                 [bounds[i] for i in rows])
        if progress is not None:
            with lock:
                done["schedules"] += min(chunk, len(schedules) - first)
                progress(done["schedules"], len(schedules))
        return _first(result, min(chunk, len(schedules) - first))

    started = time.perf_counter()
    results = map_calls(solve_batch, range(0, len(schedules), chunk), threads)
    solve_time = time.perf_counter() - started
    phases.record(phase, solve_time, f"{len(schedules)} fixed-contact NLPs")
    return ChunkedSolve(chunk, results, compile_time, solve_time)


def _first(result: FixedContactResult, n: int) -> FixedContactResult:
    """The first ``n`` schedules of ``result``."""
    return FixedContactResult(result.schedules[:n], result.variables[:n], result.cost[:n], result.status[:n],
                              result.iterations[:n], result.violation[:n],
                              jax.tree.map(lambda a: a[:n], result.solution))
