"""Host side of the relaxed planner: build the batch of starts, run it, certify every candidate, keep the best.

Two pipelines, by ``[solver.relaxed] inner``:

* ``"newton"`` (:func:`plan_newton`): the homotopy on the interior point (:mod:`~cheetah_jax.relaxed.second_order.newton_homotopy`),
  stage by stage, then the schedule search (:mod:`~cheetah_jax.relaxed.second_order.schedule_search`): fixed-contact NLPs
  (:mod:`~cheetah_jax.relaxed.second_order.fixed_contact`) on the relaxation's roundings and their cheapest flips, then a
  local search until the best certified schedule's every one-flip neighbour is solved, then restarts of it from
  other basins (structured gaits, the other roundings), keeping the cheapest. The deadline is checked
  between stages and between solves, so a cut run returns the best plan certified by then.
* ``"lbfgs"``, ``"adam"`` (:func:`plan_first_order`): the first-order homotopy and polish of every start in one
  compiled call (:mod:`~cheetah_jax.relaxed.first_order.planner`).

A candidate counts only if :func:`cheetah_jax.verify.verify_variables` passes on it (binary contacts, every
group within the run's verifier tolerance); among those the lowest objective wins, ties broken by order, so the
result is deterministic for a seed.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import jax
import numpy as np

from cheetah_jax.compilation import compile_once
from cheetah_jax.config import RelaxedOptions
from cheetah_jax import phases, program
from cheetah_jax.program import Problem, Variables
from cheetah_jax.relaxed import multistart
from cheetah_jax.relaxed.second_order import newton_homotopy, schedule_search, staged
from cheetah_jax.relaxed.first_order import planner, polish
from cheetah_jax.relaxed.first_order import sparse_jacobian as sj
from cheetah_jax.relaxed.first_order import transcription as tr
from cheetah_jax.verify import DEFAULT_TOL, Verification, verify_variables

#: How a start plan enters the batch (:func:`~cheetah_jax.relaxed.multistart.initial_guesses`).
START_MODE = "replaces start 0, its contacts softened"

_PATTERNS: dict[tuple, sj.Pattern] = {}


def constraint_pattern(problem: Problem, scale: tr.Scaling, u) -> sj.Pattern:
    """The Jacobian pattern of the constraint rows, computed once per problem structure."""
    key = problem.structure
    if key not in _PATTERNS:
        _PATTERNS[key] = sj.jacobian_pattern(lambda z: polish.constraint_residual(problem, scale, z), np.asarray(u))
    return _PATTERNS[key]


def compiled_batch(function, key: tuple, args: tuple, pattern: sj.Pattern, settings: planner.Settings):
    """``function`` compiled for ``args``' shapes (cached); returns it and the compile time (0 on a cache hit)."""
    shapes = tuple((np.shape(a), np.asarray(a).dtype.str) for a in jax.tree.leaves(args))
    batch = " x ".join(str(n) for n in np.shape(args[-1])[:-1])
    return compile_once((function.__name__, key, settings, shapes), function, args,
                        f"the relaxed program for {key[0]} x {key[1]} knots, batch {batch}",
                        pattern=pattern, settings=settings)


@dataclasses.dataclass
class Prepared:
    """Everything the jitted batch needs for one task."""

    problem: Problem
    scale: tr.Scaling
    box: tr.Box
    starts: np.ndarray


def prepare(problem: Problem, options: RelaxedOptions, seed: int, start: Variables | None = None) -> Prepared:
    scale, box = tr.scaled_bounds(problem)
    starts = multistart.initial_guesses(problem, scale, box, options.starts, seed, options.start_noise, start)
    return Prepared(problem, scale, box, starts)


@dataclasses.dataclass
class Certified:
    index: int  # start index (first-order), row of the schedule table (newton)
    variables: Variables
    objective: float
    verification: Verification


def certify(prepared: Prepared, candidates: planner.Candidate, tol: float = DEFAULT_TOL):
    """Verify each candidate of one task at ``tol``; return (best Certified | None, per-start summaries)."""
    best, rows = None, []
    for i in range(prepared.starts.shape[0]):
        u = np.asarray(candidates.u[i])
        variables = Variables(*(np.asarray(a, float) for a in tr.variables(prepared.problem, prepared.scale, u)))
        value = float(np.asarray(candidates.objective[i]))
        check = verify_variables(prepared.problem, variables, tol)
        rows.append({"start": i, "objective": value, "verified": check.ok,
                     "max_violation": check.max_violation, "failed_groups": check.failed_groups,
                     "contacts": np.asarray(variables.contact).T.astype(int).tolist()})
        if check.ok and (best is None or value < best.objective):
            best = Certified(i, variables, value, check)
    return best, rows


def plan(problem: Problem, options: RelaxedOptions, seed: int, start: Variables | None = None,
         tol: float = DEFAULT_TOL, deadline: float = np.inf) -> tuple[Certified | None, dict]:
    """Solve one task with a batch of starts; return the best candidate certified at ``tol`` and a report (its
    ``cut`` says whether the deadline (``time.time()``) stopped the work early)."""
    if options.inner == "newton":
        return plan_newton(problem, options, seed, start, tol, deadline)
    return plan_first_order(problem, options, seed, start, tol)


def staged_starts(relaxed: staged.StagedProgram, prepared: Prepared) -> np.ndarray:
    """The prepared starts as the staged program's variables (B, n): scaled, in stage order."""
    return np.stack([np.asarray(prepared.scale.to_z(u))[relaxed.order] for u in prepared.starts])


def plan_newton(problem: Problem, options: RelaxedOptions, seed: int, start: Variables | None = None,
                tol: float = DEFAULT_TOL, deadline: float = np.inf) -> tuple[Certified | None, dict]:
    relaxed = staged.relaxed_program(problem, options.continuation)
    with phases.phase("problem build", "the relaxed planner's starts"):
        prepared = prepare(problem, options, seed, start)
        x0 = staged_starts(relaxed, prepared)
    homotopy = newton_homotopy.run(problem, options, x0, deadline)
    regions = np.mean([np.asarray(relaxed.to_variables(x).region) for x in homotopy.x], axis=0)
    solves = schedule_search.FixedContactSolves(problem, options, tol, regions if problem.n_regions else None)
    found = schedule_search.search(problem, homotopy.contacts, homotopy.contact_gradient, options, tol, deadline,
                                   solves)
    best = None if found.best is None else Certified(found.best, found.plans[found.best],
                                                        found.rows[found.best]["objective"],
                                                        found.checks[found.best])
    first = next((row for row in found.rows if row["verified"]), None)
    report: dict[str, Any] = {
        "compile_time_s": homotopy.compile_time_s + found.compile_time_s,
        "batch_time_s": homotopy.solve_time_s + found.solve_time_s,
        "homotopy_time_s": homotopy.solve_time_s,
        "search_time_s": found.solve_time_s,
        "verify_time_s": found.verify_time_s,
        "cut": homotopy.stages_run < options.penalty_stages or found.cut,
        "stages_run": homotopy.stages_run,
        "starts_run": len(homotopy.x),
        "homotopy_iterations": homotopy.iterations.sum(axis=0).astype(int).tolist(),
        "final_non_integrality": (homotopy.non_integrality[-1].tolist() if homotopy.stages_run else None),
        "roundings": sorted({program.sequence_label(c >= 0.5) for c in homotopy.contacts}),
        "schedules": found.rows,
        "certified": sum(r["verified"] for r in found.rows),
        # seconds of solving (homotopy, then the search) until the first certified plan and until the returned one
        "first_certified_s": None if first is None else homotopy.solve_time_s + first["done_s"],
        "best_found_s": None if best is None else homotopy.solve_time_s + found.rows[best.index]["done_s"],
        "best_schedule": None if best is None else found.rows[best.index]["schedule"],
        "one_flip_optimal": found.one_flip_optimal,
    }
    return best, report


def plan_first_order(problem: Problem, options: RelaxedOptions, seed: int, start: Variables | None = None,
                     tol: float = DEFAULT_TOL) -> tuple[Certified | None, dict]:
    prepared = prepare(problem, options, seed, start)
    pattern = constraint_pattern(problem, prepared.scale, prepared.starts[0])
    settings = planner.settings_from_options(options)
    args = (problem, prepared.scale, prepared.box, jax.numpy.asarray(prepared.starts))
    compiled, compile_time = compiled_batch(planner.solve_starts, problem.structure, args, pattern, settings)
    started = time.perf_counter()
    candidates = jax.block_until_ready(compiled(*args))
    batch_time = time.perf_counter() - started
    phases.record("iterations", batch_time, "first-order homotopy and polish")
    started = time.perf_counter()
    with phases.phase("verification", "every start's candidate"):
        best, rows = certify(prepared, candidates, tol)
    report: dict[str, Any] = {
        "compile_time_s": compile_time,
        "batch_time_s": batch_time,
        "verify_time_s": time.perf_counter() - started,
        "starts": rows,
        "certified": sum(r["verified"] for r in rows),
        "best_start": None if best is None else best.index,
        "cut": False,
        "evaluations": np.asarray(candidates.evaluations).tolist(),
        "final_non_integrality": np.asarray(candidates.non_integrality[:, -1]).tolist(),
    }
    return best, report


def stack_trees(trees):
    return jax.tree.map(lambda *leaves: np.stack([np.asarray(leaf) for leaf in leaves]), *trees)


def plan_tasks(problems: list[Problem], options: RelaxedOptions, seed: int,
               tol: float = DEFAULT_TOL) -> tuple[list[Certified | None], dict]:
    """Solve tasks of one structure in one compiled call (vmapped over tasks and starts); certify each at ``tol``."""
    keys = {problem.structure for problem in problems}
    if len(keys) != 1:
        raise ValueError("plan_tasks needs tasks of one structure (grid, contact resolution, task kind, terrain)")
    prepared = [prepare(problem, options, seed) for problem in problems]
    pattern = constraint_pattern(problems[0], prepared[0].scale, prepared[0].starts[0])
    settings = planner.settings_from_options(options)
    args = (stack_trees(problems), stack_trees([p.scale for p in prepared]), stack_trees([p.box for p in prepared]),
            np.stack([p.starts for p in prepared]))
    compiled, compile_time = compiled_batch(planner.solve_tasks, keys.pop(), args, pattern, settings)
    started = time.perf_counter()
    candidates = jax.block_until_ready(compiled(*args))
    batch_time = time.perf_counter() - started
    results = []
    for t, task in enumerate(prepared):
        results.append(certify(task, jax.tree.map(lambda a: a[t], candidates), tol)[0])
    return results, {"compile_time_s": compile_time, "batch_time_s": batch_time}
