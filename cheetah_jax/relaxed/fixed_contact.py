"""The planning program with its contacts pinned, solved by the JAX interior point, many schedules at once.

For a 0/1 contact schedule ``s`` the continuous program is the one :func:`cheetah_jax.solvers.nlp.solve_fixed_contacts`
hands to Ipopt: ``min J(z)`` over the program's rows and :func:`~cheetah_jax.program.variable_bounds`, with the
contact entries fixed to ``s`` and started from ``initial_guess(problem, s)``. Here the contacts are a
parameter of the functions rather than variables, and the remaining variables are reordered by knot for the
banded Newton steps of :mod:`cheetah_jax.optim.interior_point`:

    x = [w_0, w_1, ..., w_N, d],    w_k = (body_k (6), foot_pos_k (4), foot_vel_k (4), force_k (4)),

``d`` the phase durations (global variables, a border of the banded matrix).

**Pinned rows become bounds.** With the contacts fixed, the big-M rows ``+-Pdot / M_v <= 1 - c`` and
``+-F / M_f <= c`` say ``|Pdot| <= M_v (1 - c)`` and ``|F| <= M_f c``, and on flat ground (height ``h0``) the
gap and terrain rows say ``h0 <= P_y <= h0 + M_h (1 - c)``. These are applied as variable bounds too
(:func:`schedule_bounds`), so a stance foot's velocity and height and a swinging foot's force are fixed
variables rather than pairs of inequality rows with no interior (where an interior point's multipliers
diverge). The rows stay in the program; the feasible set is unchanged. A periodic task ties knot N to
knot 0, so there knot 0 joins the globals and the stages are knots 1..N. Every schedule shares one compiled
solver; a batch of schedules is one ``vmap``-ed call (its while loops run until the slowest member stops).
"""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from cheetah_jax import program
from cheetah_jax.optim import interior_point
from cheetah_jax.optim.interior_point import IpOptions, StagedNlp
from cheetah_jax.optim.solution import OptimStatus, Solution
from cheetah_jax.program import JAX, Layout, Problem
from cheetah_jax.verify import DEFAULT_TOL, Verification, verify_variables

KNOT_FIELDS = ("body", "foot_pos", "foot_vel", "force")

#: Interior-point options for these NLPs: Ipopt's defaults but mu_init = 1 (Ipopt: 0.1). Measured on
#: configs/translate.toml (results/newton): with 1.0 every sequence Ipopt certified is certified at Ipopt's cost
#: (within 1e-7) in fewer iterations; with 0.1 two of them end in another local optimum 2-3 % dearer.
FIXED_CONTACT_OPTIONS = IpOptions(mu_init=1.0)


@dataclasses.dataclass(frozen=True, eq=False)
class FixedContactProgram:
    """The stage-ordered NLP of one problem structure; ``order[i]`` is the flat-layout index of ``x[i]``."""

    problem: Problem
    layout: Layout
    order: np.ndarray
    nlp: StagedNlp
    bounds: tuple[program.Variables, program.Variables]  # variable_bounds(problem)

    def to_x(self, variables: program.Variables) -> np.ndarray:
        return np.asarray(self.layout.flatten(variables, np), float)[self.order]

    def to_variables(self, x, contact) -> program.Variables:
        """Variables from stage-ordered ``x`` and the pinned contacts (works on JAX and NumPy arrays)."""
        return _to_variables(self.layout, self.order, x, contact)


def _to_variables(layout: Layout, order: np.ndarray, x, contact) -> program.Variables:
    xp = jnp if isinstance(x, jax.Array) else np
    z = xp.zeros(layout.size, dtype=x.dtype)
    where = layout.slices["contact"]
    if xp is jnp:
        z = z.at[order].set(x).at[where].set(jnp.ravel(contact))
    else:
        z[order], z[where] = x, np.ravel(contact)
    return layout.unflatten(z)


def _stage_order(problem: Problem, layout: Layout, periodic: bool) -> tuple[np.ndarray, int, int]:
    """Flat indices in stage order, the stage size and the number of globals."""
    per_knot = []
    for k in range(problem.n_knots):
        idx = []
        for name in KNOT_FIELDS:
            start, size = layout.slices[name].start, math.prod(layout.shapes._asdict()[name][1:])
            idx.extend(range(start + k * size, start + (k + 1) * size))
        per_knot.append(idx)
    durations = list(range(layout.slices["durations"].start, layout.slices["durations"].stop))
    stage_knots = per_knot[1:] if periodic else per_knot
    globals_ = (per_knot[0] if periodic else []) + durations
    return np.array(sum(stage_knots, []) + globals_), len(per_knot[0]), len(globals_)


def fixed_contact_program(problem: Problem) -> FixedContactProgram:
    """Build the stage-ordered NLP of ``problem`` (host side: bounds, ordering and the row structure)."""
    layout = Layout(problem)
    periodic = problem.task_kind == "periodic"
    order, stage_size, n_globals = _stage_order(problem, layout, periodic)
    lower, upper = program.variable_bounds(problem)
    lo = np.asarray(layout.flatten(lower, np), float)[order]
    hi = np.asarray(layout.flatten(upper, np), float)[order]

    def objective(x, contact):
        return program.objective(problem, _to_variables(layout, order, x, contact), JAX)

    def equalities(x, contact):
        return program.equality_residuals(problem, _to_variables(layout, order, x, contact), JAX)

    def inequalities(x, contact):
        return program.inequality_residuals(problem, _to_variables(layout, order, x, contact), JAX)

    schedule = np.ones(problem.contact_shape)  # the row structure does not depend on the contact values
    x_example = np.asarray(layout.flatten(program.initial_guess(problem, schedule), np), float)[order]
    n_stages = problem.n_knots - (1 if periodic else 0)
    nlp = interior_point.staged_nlp(objective, equalities, inequalities, lo, hi, x_example, jnp.asarray(schedule),
                                    n_stages=n_stages, stage_size=stage_size, n_globals=n_globals)
    return FixedContactProgram(problem, layout, order, nlp, (lower, upper))


def schedule_bounds(fcp: FixedContactProgram, schedule) -> tuple[np.ndarray, np.ndarray]:
    """Stage-ordered bounds of one schedule: ``variable_bounds`` and the rows that pin variables (see above)."""
    problem = fcp.problem
    lower, upper = (program.Variables(*(np.array(part, float) for part in side)) for side in fcp.bounds)
    c = program.contact_per_knot(problem, np.asarray(schedule, float))[..., None]  # (N+1, 2, 1)
    speed, force = float(problem.big_m_velocity) * (1.0 - c), float(problem.big_m_force) * c
    np.minimum(upper.foot_vel, speed, out=upper.foot_vel)
    np.maximum(lower.foot_vel, -speed, out=lower.foot_vel)
    np.minimum(upper.force, force, out=upper.force)
    np.maximum(lower.force, -force, out=lower.force)
    if problem.terrain.angle == 0.0:
        ground = float(problem.terrain.height(0.0, np))
        top = ground + float(problem.big_m_height) * (1.0 - c[..., 0])
        lower.foot_pos[..., 1] = np.maximum(lower.foot_pos[..., 1], ground)
        upper.foot_pos[..., 1] = np.minimum(upper.foot_pos[..., 1], top)
    return fcp.to_x(lower), fcp.to_x(upper)


def batch_solver(fcp: FixedContactProgram, options: IpOptions = FIXED_CONTACT_OPTIONS, lanes: int | None = 1):
    """A jitted ``(x0, contacts, lower, upper) -> Solution``, every argument batched (B, ...); one compile per B.

    ``lanes`` schedules are solved side by side by ``vmap`` and the groups one after another (``lax.map``);
    ``lanes=None`` vmaps the whole batch. A vmapped while loop runs until its slowest member stops, and on
    CPU the lanes do not share work, so one lane (a loop over schedules inside the compiled call) is fastest
    there; wider lanes are for accelerators.
    """
    def one(args):
        x0, contact, lower, upper = args
        return interior_point.solve(fcp.nlp, x0, contact, options, bounds=(lower, upper))

    if lanes is None:
        return jax.jit(jax.vmap(lambda *args: one(args)))
    return jax.jit(lambda *args: jax.lax.map(one, args, batch_size=lanes))


def initial_points(fcp: FixedContactProgram, schedules) -> np.ndarray:
    """``initial_guess(problem, s)`` of every schedule, stage-ordered, (B, n)."""
    return np.stack([fcp.to_x(program.initial_guess(fcp.problem, s)) for s in schedules])


def batch_inputs(fcp: FixedContactProgram, schedules) -> tuple[jnp.ndarray, ...]:
    """The batched arguments of :func:`batch_solver` for ``schedules`` (B, *contact_shape)."""
    bounds = [schedule_bounds(fcp, s) for s in schedules]
    return (jnp.asarray(initial_points(fcp, schedules)), jnp.asarray(np.asarray(schedules, float)),
            jnp.asarray(np.stack([lo for lo, _ in bounds])), jnp.asarray(np.stack([hi for _, hi in bounds])))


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


def solve_schedules(fcp: FixedContactProgram, schedules, solver=None, options: IpOptions = FIXED_CONTACT_OPTIONS
                    ) -> FixedContactResult:
    """Solve every schedule (B, *contact_shape) from its initial guess in one batched call."""
    schedules = np.asarray(schedules, float).reshape((-1,) + fcp.problem.contact_shape)
    solver = batch_solver(fcp, options) if solver is None else solver
    sol = jax.block_until_ready(solver(*batch_inputs(fcp, schedules)))
    x = np.asarray(sol.value)
    return FixedContactResult(
        schedules=schedules, variables=[fcp.to_variables(x[i], schedules[i]) for i in range(len(schedules))],
        cost=np.asarray(sol.objective), status=np.asarray(sol.status), iterations=np.asarray(sol.stats.iterations),
        violation=np.asarray(sol.stats.violation), solution=sol)


def certify(fcp: FixedContactProgram, result: FixedContactResult, tol: float = DEFAULT_TOL) -> list[Verification]:
    """The verifier's verdict on every schedule's plan against the binary-contact program."""
    return [verify_variables(fcp.problem, v, tol) for v in result.variables]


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


def compiled_batch_solver(fcp: FixedContactProgram, chunk: int, options: IpOptions) -> tuple[object, float]:
    """:func:`batch_solver` compiled for batches of ``chunk``, cached per problem (its numbers are constants of the
    compiled program), chunk and options; returns it and the compile seconds (0 when cached)."""
    from cheetah_jax.compilation import compile_once

    problem = fcp.problem
    leaves, treedef = jax.tree.flatten(problem)
    key = ("fixed_contact", treedef, tuple(np.asarray(leaf).tobytes() for leaf in leaves), chunk, options)
    example = batch_inputs(fcp, [np.ones(problem.contact_shape)] * chunk)
    return compile_once(key, batch_solver(fcp, options), example,
                        f"the fixed-contact interior point for {problem.n_phases} x {problem.knots_per_phase} knots, "
                        f"batch {chunk}")


def solve_until(fcp: FixedContactProgram, schedules, deadline: float, chunk: int = 64,
                options: IpOptions = FIXED_CONTACT_OPTIONS, progress=None) -> ChunkedSolve:
    """Solve ``schedules`` in compiled batches of ``chunk``; no batch starts after ``deadline`` (``time.time()``).

    A batch runs to its end once started (its iteration limit ``options.max_iter`` bounds it), so the deadline
    is kept to within one batch's time. ``progress(done, total)`` is called after each batch.
    """
    schedules = np.asarray(schedules, float).reshape((-1,) + fcp.problem.contact_shape)
    chunk = max(1, min(chunk, len(schedules)))
    compiled, compile_time = compiled_batch_solver(fcp, chunk, options)
    results: list[FixedContactResult | None] = []
    started = time.perf_counter()
    for first in range(0, len(schedules), chunk):
        if time.time() > deadline:
            results.append(None)
            continue
        part = schedules[first:first + chunk]
        padded = np.concatenate([part, np.repeat(part[-1:], chunk - len(part), axis=0)])
        result = solve_schedules(fcp, padded, compiled, options)
        results.append(_first(result, len(part)))
        if progress is not None:
            progress(min(first + chunk, len(schedules)), len(schedules))
    return ChunkedSolve(chunk, results, compile_time, time.perf_counter() - started)


def _first(result: FixedContactResult, n: int) -> FixedContactResult:
    """The first ``n`` schedules of ``result``."""
    return FixedContactResult(result.schedules[:n], result.variables[:n], result.cost[:n], result.status[:n],
                              result.iterations[:n], result.violation[:n],
                              jax.tree.map(lambda a: a[:n], result.solution))
