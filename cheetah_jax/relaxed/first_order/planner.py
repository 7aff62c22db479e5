"""One relaxed solve from one start, as a single traced function, and its batched forms.

``solve_start``: homotopy (:mod:`homotopy`) -> round and polish (:mod:`polish`: augmented Lagrangian, then SQP
steps on the active rows, then a Gauss-Newton projection onto the constraints). ``solve_starts`` maps it over a batch of starts of one task, ``solve_tasks`` over tasks
too, in one compiled call each. ``vmap_width`` chooses how: 0 vmaps the whole batch (every ``while_loop`` then
runs until its slowest member stops), ``w > 0`` runs ``lax.map`` over chunks of ``w`` vmapped solves, which on
a CPU is often faster per solve (task numbers are leaves of :class:`~cheetah_jax.program.Problem`, so a batch of tasks is a batched
Problem). All are jitted with the settings static. Which candidate is a plan is decided on the host by the
verifier (:mod:`cheetah_jax.relaxed.search`).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from cheetah_jax.optim import AlOptions, LbfgsOptions, AdamOptions
from cheetah_jax.program import Problem
from cheetah_jax.relaxed.first_order import homotopy, polish
from cheetah_jax.relaxed.first_order import sparse_jacobian as sj
from cheetah_jax.relaxed.first_order import transcription as tr
from cheetah_jax.config import RelaxedOptions


class Settings(NamedTuple):
    """Static (hashable) settings of a traced solve, derived from :class:`RelaxedOptions`."""

    stage: AlOptions
    polish: AlOptions
    weights: tuple[float, ...]
    complementarity: float
    sqp_steps: int
    sqp_regularization: float
    newton_steps: int  # Gauss-Newton feasibility-projection steps at the end (``RelaxedOptions.newton_steps``)
    cg_iterations: int
    vmap_width: int  # 0: vmap the whole batch; w > 0: lax.map over chunks of w vmapped solves


def settings_from_options(options: RelaxedOptions) -> Settings:
    def al(outer: int, iters: int, tol: float, gtol_start: float) -> AlOptions:
        return AlOptions(
            max_outer=outer, ctol=tol, gtol=tol, gtol_start=gtol_start, rho0=10.0, rho_growth=3.0, rho_max=1e4,
            inner=options.inner,
            lbfgs=LbfgsOptions(max_iters=iters, memory=options.lbfgs_memory),
            adam=AdamOptions(max_iters=iters, learning_rate=options.adam_learning_rate, decay_steps=iters / 2),
        )

    weights = homotopy.penalty_schedule(options.penalty_start, options.penalty_end, options.penalty_stages)
    return Settings(
        stage=al(options.outer_per_stage, options.inner_iters, 1e-6, 1e-2),
        polish=al(options.polish_outer, options.polish_inner_iters, options.tolerance, 1e-3),
        weights=tuple(float(w) for w in weights),
        complementarity=options.complementarity,
        sqp_steps=options.sqp_steps,
        sqp_regularization=options.sqp_regularization,
        newton_steps=options.newton_steps,
        cg_iterations=200,
        vmap_width=options.vmap_width,
    )


class Candidate(NamedTuple):
    """What the host needs of one start's solve: the point to verify, its cost, and how the homotopy went."""

    u: jnp.ndarray  # scaled point after the projection
    objective: jnp.ndarray
    non_integrality: jnp.ndarray  # (S,) sum c (1 - c) after each homotopy stage
    evaluations: jnp.ndarray  # value-and-gradient evaluations, homotopy and polish


def violation(problem: Problem, scale: tr.Scaling, u):
    """Largest scaled constraint violation (equalities |r|, inequalities max(r, 0))."""
    eq, ineq = tr.equalities(problem, scale, u), tr.inequalities(problem, scale, u)
    return jnp.maximum(jnp.max(jnp.abs(eq)), jnp.max(jnp.maximum(ineq, 0.0)))


def _better(problem: Problem, scale: tr.Scaling, a, b, feasible: float = 1e-7):
    """The feasible one of lower cost, else the less violated one (the SQP steps are a gamble, not a given)."""
    va, vb = violation(problem, scale, a), violation(problem, scale, b)
    fa, fb = tr.objective(problem, scale, a), tr.objective(problem, scale, b)
    take_b = jnp.where((va <= feasible) & (vb <= feasible), fb < fa, vb < va)
    return jnp.where(take_b, b, a)


def solve_start(problem: Problem, scale: tr.Scaling, box: tr.Box, u0, pattern: sj.Pattern,
                settings: Settings) -> Candidate:
    relaxed = homotopy.relax(problem, scale, box, u0, settings.weights, settings.complementarity, settings.stage)
    polished = polish.polish(problem, scale, box, relaxed.u, relaxed.multipliers, settings.polish)
    pinned = tr.pin_contacts(problem, scale, box, polish.rounded_contacts(problem, scale, relaxed.u))

    def project(u):
        return polish.project_feasible(problem, scale, pinned, u, pattern, settings.newton_steps,
                                       settings.cg_iterations)

    stepped, _ = polish.sqp_polish(problem, scale, pinned, polished.value, polished.state.inequality, pattern,
                                   settings.sqp_steps, settings.cg_iterations,
                                   regularization=settings.sqp_regularization)
    u = _better(problem, scale, project(polished.value), project(stepped))
    return Candidate(u, tr.objective(problem, scale, u), relaxed.non_integrality,
                     relaxed.evaluations + polished.stats.evaluations)


def _over_starts(problem, scale, box, starts, pattern, settings):
    one = functools.partial(solve_start, problem, scale, box, pattern=pattern, settings=settings)
    if settings.vmap_width == 0:
        return jax.vmap(one)(starts)
    return jax.lax.map(one, starts, batch_size=settings.vmap_width)


@functools.partial(jax.jit, static_argnames=("pattern", "settings"))
def solve_starts(problem, scale, box, starts, pattern, settings):
    """Candidates of one task from a batch of starts (B, n)."""
    return _over_starts(problem, scale, box, starts, pattern, settings)


@functools.partial(jax.jit, static_argnames=("pattern", "settings"))
def solve_tasks(problems, scales, boxes, starts, pattern, settings):
    """Candidates of a batch of tasks (T) from their starts (T, B, n); vmapped over tasks like over starts."""
    per_task = functools.partial(_over_starts, pattern=pattern, settings=settings)
    if settings.vmap_width == 0:
        return jax.vmap(per_task)(problems, scales, boxes, starts)
    return jax.lax.map(lambda args: per_task(*args), (problems, scales, boxes, starts), batch_size=settings.vmap_width)
