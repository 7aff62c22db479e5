"""The planning program in stage order for the interior point, its contacts fixed or relaxed.

The banded Newton steps of :mod:`cheetah_jax.optim.second_order.interior_point` need the variables ordered by knot:

    x = [w_0, w_1, ..., w_N, globals],   w_k = (body_k (6), foot_pos_k (4), foot_vel_k (4), force_k (4)[, c_k (2)]
                                                [, s_k (2 R)]),

* **fixed contacts** (:func:`fixed_program`): the contacts are a parameter, not variables; the functions take
  ``params = FixedParams(problem, contact)``;
* **relaxed contacts** (:func:`relaxed_program`): the contacts are variables in ``[0, 1]``, in their knot's stage
  (``contact_per = "knot"``) or among the globals (``"phase"``); the functions take
  ``params = RelaxedParams(problem, weight, tau)``, the homotopy's weight on ``sum c (1 - c)`` and, with the
  Scholtes continuation, the bound ``tau`` on the contact products (:func:`scholtes_rows`).

Foothold region bits ``s`` (:mod:`cheetah_jax.program.footholds`) are variables in both programs (a fixed-contact
schedule pins them by their bounds), in their knot's stage or, per phase, among the globals; the relaxed
program's homotopy weight multiplies ``sum c (1 - c) + sum s (1 - s)``.

The globals are the phase durations, the per-phase contacts when relaxed, and for a periodic task knot 0 (the
periodic rows tie knot N to knot 0, which would reach across every stage), so its stages are knots 1..N.

**Standing feet on a slope.** With the contacts fixed, a standing foot's rows ``gap / M_h <= 0`` and ``-gap <= 0``
pin it to the terrain: a pair of inequalities with no interior, where an interior point's multipliers diverge.
On flat ground :func:`~cheetah_jax.relaxed.second_order.fixed_contact.schedule_bounds` turns them into a bound on the foot's
height; on a slope the terrain height depends on ``P_x``, so the fixed-contact program states them as one
equality row ``c gap / M_h = 0`` instead, the pair replaced by inert rows. The feasible set is unchanged.

**The task's numbers are traced.** The residuals read the numbers from the :class:`~cheetah_jax.program.Problem`
in ``params``, so one compiled solver serves every task of one structure (``Problem.structure``: grid,
contact resolution, scheme, task kind, terrain kind; a slope's angle is a number), and a batch may mix tasks. Programs are built once per
structure in a process (:func:`fixed_program`, :func:`relaxed_program` cache them).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cheetah_jax import phases, program
from cheetah_jax.compilation import compile_once
from cheetah_jax.optim.second_order import interior_point
from cheetah_jax.optim.second_order.interior_point import StagedNlp
from cheetah_jax.program import JAX, Layout, Problem

KNOT_FIELDS = ("body", "foot_pos", "foot_vel", "force")
Continuation = Literal["penalty", "scholtes"]


class FixedParams(NamedTuple):
    problem: Problem
    contact: Any  # contact_shape, 0/1


class RelaxedParams(NamedTuple):
    problem: Problem
    weight: Any  # homotopy weight on sum c (1 - c)
    tau: Any  # Scholtes bound on the contact products (unused by the penalty continuation)


@dataclasses.dataclass(frozen=True, eq=False)
class StagedProgram:
    """The stage-ordered NLP of one problem structure; ``order[i]`` is the flat-layout index of ``x[i]``."""

    example: Problem  # the task it was built from: its structure is the program's, its numbers are examples
    kind: str  # "fixed" or "relaxed-<continuation>"
    layout: Layout
    order: np.ndarray
    nlp: StagedNlp

    @property
    def structure(self) -> tuple:
        return self.example.structure

    def to_x(self, variables: program.Variables) -> np.ndarray:
        return np.asarray(self.layout.flatten(variables, np), float)[self.order]

    def to_variables(self, x, contact=None) -> program.Variables:
        """Variables from stage-ordered ``x`` (and the contacts, for a fixed-contact program); JAX or NumPy."""
        return _to_variables(self.layout, self.order, x, contact)

    def bounds(self, problem: Problem) -> tuple[np.ndarray, np.ndarray]:
        """Stage-ordered :func:`~cheetah_jax.program.variable_bounds` of one task."""
        return tuple(self.to_x(side) for side in program.variable_bounds(problem))


def _to_variables(layout: Layout, order: np.ndarray, x, contact=None) -> program.Variables:
    xp = jnp if isinstance(x, jax.Array) else np
    z = xp.zeros(layout.size, dtype=x.dtype)
    if xp is jnp:
        z = z.at[order].set(x)
        if contact is not None:
            z = z.at[layout.slices["contact"]].set(jnp.ravel(contact))
    else:
        z[order] = x
        if contact is not None:
            z[layout.slices["contact"]] = np.ravel(contact)
    return layout.unflatten(z)


def _stage_order(problem: Problem, layout: Layout, relaxed: bool) -> tuple[np.ndarray, int, int]:
    """Flat indices in stage order, the stage size and the number of globals."""
    def indices(name, row):
        start, size = layout.slices[name].start, math.prod(layout.shapes._asdict()[name][1:])
        return list(range(start + row * size, start + (row + 1) * size))

    def whole(name):
        return list(range(layout.slices[name].start, layout.slices[name].stop))

    per_knot_bits = problem.contact_per == "knot"
    knot_contacts = relaxed and per_knot_bits
    per_knot = [sum((indices(name, k) for name in KNOT_FIELDS), []) + (indices("contact", k) if knot_contacts else [])
                + (indices("region", k) if per_knot_bits else []) for k in range(problem.n_knots)]
    phase_bits = ((whole("contact") if relaxed and not knot_contacts else [])
                  + ([] if per_knot_bits else whole("region")))
    periodic = problem.task_kind == "periodic"
    stage_knots = per_knot[1:] if periodic else per_knot
    globals_ = (per_knot[0] if periodic else []) + phase_bits + whole("durations")
    return np.array(sum(stage_knots, []) + globals_), len(per_knot[0]), len(globals_)


def scholtes_rows(problem: Problem, v: program.Variables, tau):
    """Scholtes-style products of a contact and what it switches, each ``<= tau`` (per knot and foot):

        c gap / M_h,    (1 - c) F_n / M_f,    c |Pdot|^2 / M_v^2.

    With binary contacts they are zero whenever the big-M rows hold, so they only cut fractional contacts:
    as ``tau -> 0`` a half-contact can neither push nor fly nor slide, which drives ``c`` to 0 or 1.
    """
    c = program.contact_per_knot(problem, v.contact)
    nx, ny = problem.terrain.normal(v.foot_pos[..., 0], JAX)
    normal_force = v.force[..., 0] * nx + v.force[..., 1] * ny
    gap = v.foot_pos[..., 1] - problem.terrain.height(v.foot_pos[..., 0], JAX)
    speed = jnp.sum(v.foot_vel ** 2, axis=-1)
    rows = jnp.stack([c * gap / problem.big_m_height, (1.0 - c) * normal_force / problem.big_m_force,
                      c * speed / problem.big_m_velocity ** 2], axis=-1)
    return rows.ravel() - tau


def _stance_rows(problem: Problem, v: program.Variables) -> np.ndarray:
    """Indices, in ``inequality_residuals``, of each knot's and foot's (N+1 x 2) rows ``gap / M_h <= 1 - c``
    (the contact group's first) and ``-gap <= 0`` (the terrain group), as an (N+1) 2 x 2 array."""
    offsets, start = {}, 0
    for group in program.CONSTRAINT_GROUPS:
        if group.kind is program.Kind.INEQUALITY:
            shape = np.shape(group.residual(problem, v, np))
            offsets[group.name] = (start, shape)
            start += int(np.prod(shape))
    (contact, contact_shape), (terrain, terrain_shape) = offsets["contact"], offsets["terrain"]
    feet = np.arange(contact_shape[0] * contact_shape[1])
    return np.stack([contact + feet * contact_shape[2], terrain + feet * terrain_shape[2]], axis=1)


#: The slope (rad) a sloped program's derivative patterns are probed at: a zero angle would hide the terms that
#: the height's dependence on the foot's x puts in the rows (the angle is traced, so the program serves every one).
PROBE_ANGLE = 0.1


def _build(problem: Problem, kind: str) -> StagedProgram:
    if problem.terrain.sloped:
        problem = dataclasses.replace(problem, terrain=dataclasses.replace(problem.terrain, angle_rad=PROBE_ANGLE))
    layout = Layout(problem)
    relaxed = kind != "fixed"
    order, stage_size, n_globals = _stage_order(problem, layout, relaxed)
    lower, upper = program.variable_bounds(problem)
    lo, hi = (np.asarray(layout.flatten(side, np), float)[order] for side in (lower, upper))
    schedule = np.ones(problem.contact_shape)  # the row structure does not depend on the contact values
    guess = program.initial_guess(problem, schedule)

    if relaxed:
        def variables(x, params):
            return _to_variables(layout, order, x)

        def objective(x, params: RelaxedParams):
            v = variables(x, params)
            return (program.objective(params.problem, v, JAX)
                    + params.weight * (jnp.sum(v.contact * (1.0 - v.contact)) + jnp.sum(v.region * (1.0 - v.region))))

        def inequalities(x, params: RelaxedParams):
            v = variables(x, params)
            rows = program.inequality_residuals(params.problem, v, JAX)
            if kind == "relaxed-scholtes":
                rows = jnp.concatenate([rows, scholtes_rows(params.problem, v, params.tau)])
            return rows

        def equalities(x, params: RelaxedParams):
            return program.equality_residuals(params.problem, variables(x, params), JAX)

        params_example = RelaxedParams(problem, 1.0, 1.0)
        x_example = np.asarray(layout.flatten(guess._replace(contact=np.full(problem.contact_shape, 0.5)), np),
                               float)[order]
    else:
        sloped = problem.terrain.sloped
        on_terrain = _stance_rows(problem, guess)

        def variables(x, params: FixedParams):
            return _to_variables(layout, order, x, params.contact)

        def objective(x, params: FixedParams):
            return program.objective(params.problem, variables(x, params), JAX)

        def inequalities(x, params: FixedParams):
            rows = program.inequality_residuals(params.problem, variables(x, params), JAX)
            if sloped:  # a standing foot's two terrain rows become the equality below; -1 <= 0 keeps them inert
                c = program.contact_per_knot(params.problem, params.contact).ravel()
                rows = rows.at[on_terrain].set((1.0 - c[:, None]) * rows[on_terrain] - c[:, None])
            return rows

        def equalities(x, params):
            v = variables(x, params)
            rows = program.equality_residuals(params.problem, v, JAX)
            if not sloped:
                return rows
            c = program.contact_per_knot(params.problem, params.contact)
            gap = v.foot_pos[..., 1] - params.problem.terrain.height(v.foot_pos[..., 0], JAX)
            return jnp.concatenate([rows, (c * gap / params.problem.big_m_height).ravel()])

        params_example = FixedParams(problem, jnp.asarray(schedule))
        x_example = np.asarray(layout.flatten(guess, np), float)[order]


    n_stages = problem.n_knots - (1 if problem.task_kind == "periodic" else 0)
    nlp = interior_point.staged_nlp(objective, equalities, inequalities, lo, hi, x_example, params_example,
                                    n_stages=n_stages, stage_size=stage_size, n_globals=n_globals,
                                    key=(problem.structure, kind))
    return StagedProgram(problem, kind, layout, order, nlp)


_PROGRAMS: dict[tuple, StagedProgram] = {}


def _cached(problem: Problem, kind: str) -> StagedProgram:
    key = (problem.structure, kind)
    if key not in _PROGRAMS:
        with phases.phase("problem build", f"the {kind} staged program"):
            _PROGRAMS[key] = _build(problem, kind)
    return _PROGRAMS[key]


def fixed_program(problem: Problem) -> StagedProgram:
    """The fixed-contact program of ``problem``'s structure (built once per structure in this process)."""
    return _cached(problem, "fixed")


def relaxed_program(problem: Problem, continuation: Continuation = "penalty") -> StagedProgram:
    """The relaxed program (contacts in [0, 1]) of ``problem``'s structure, with the rows of ``continuation``."""
    return _cached(problem, f"relaxed-{continuation}")


def numeric(problem: Problem) -> Problem:
    """``problem`` with every numeric leaf a float64 array, so every task of a structure meets one compiled program
    (Python floats would be traced as weakly typed values, a different signature)."""
    return jax.tree.map(lambda leaf: np.asarray(leaf, float), problem)


def stack_problems(problems) -> Problem:
    """A batch of problems of one structure as one Problem with a leading axis on every numeric leaf."""
    structures = {p.structure for p in problems}
    if len(structures) != 1:
        raise ValueError("a batch needs problems of one structure (grid, contact resolution, scheme, task kind, "
                         "terrain)")
    return jax.tree.map(lambda *leaves: np.stack([np.asarray(leaf, float) for leaf in leaves]), *problems)


def contact_gradient(sp: StagedProgram, problem: Problem, x, y, lam, contact=None) -> np.ndarray:
    """``d/dc (J + y^T h + lam^T g)`` (B, *contact_shape) at each point of the batch ``x`` (B, n) with its
    multipliers: the first-order change of the cost, the rows priced by their multipliers, when the contacts
    move. For a relaxed program the homotopy's terms are left out (weight 0, the Scholtes rows' multipliers
    dropped); ``contact`` (B, *contact_shape) gives a fixed-contact program's contacts."""
    n_program_rows = np.size(program.inequality_residuals(sp.example, program.initial_guess(sp.example), np))
    shape = sp.layout.shapes.contact
    in_x = np.argsort(sp.order)[sp.layout.slices["contact"]]  # where each contact entry sits in x (relaxed)

    def lagrangian(x, y, lam, params):
        return (sp.nlp.objective(x, params) + jnp.dot(y, sp.nlp.equalities(x, params))
                + jnp.dot(lam, sp.nlp.inequalities(x, params)))

    def gradient(problem, x, y, lam, contact):
        if contact is None:
            lam = lam.at[n_program_rows:].set(0.0)
            grad = jax.grad(lagrangian)(x, y, lam, RelaxedParams(problem, 0.0, 1.0))
            return grad[in_x].reshape(shape)
        return jax.grad(lambda c: lagrangian(x, y, lam, FixedParams(problem, c)))(contact)

    args = (numeric(problem), jnp.asarray(x), jnp.asarray(y), jnp.asarray(lam),
            None if contact is None else jnp.asarray(contact, float))
    batched = jax.jit(jax.vmap(gradient, in_axes=(None, 0, 0, 0, None if contact is None else 0)))
    compiled, _ = compile_once(("contact_gradient", sp.structure, sp.kind, len(x)), batched, args,
                               "the program's contact gradient")
    return np.asarray(compiled(*args))
