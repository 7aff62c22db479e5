"""Where one interior-point iteration's time goes, on a fixed-contact program (issue 23, item 4).

An iteration of :func:`cheetah_jax.optim.second_order.interior_point.solve` evaluates the objective's value and
gradient, the constraints and their Jacobian blocks (compressed forward products), the Hessian blocks of the
Lagrangian, assembles the condensed Newton matrix ``W + J^T diag(w) J`` (plus diagonals), factorises it by block
Cholesky (once per inertia-correction attempt), solves with the factor twice (one refinement step), and
evaluates the merit function once per line-search trial. This benchmark jits each of those parts on its own at
the converged point of one schedule of ``config``, times it (median of ``repeats`` calls), and sets their sum
beside the measured time of a whole iteration (the compiled solver's seconds over its iterations). Parts
compiled alone are not fused with their neighbours, so the sum is an estimate of the shares, not a budget.

Written to ``results/iteration/<run id>/``: ``iteration.json`` and ``table.md``, with the load average.

    python benchmarks/iteration.py configs/bench_iteration.toml
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from cheetah_jax import program
from cheetah_jax.config import ConfigError, load_flat_config, load_plan_config
from cheetah_jax.io import atomic_write_text, new_recorded_run, write_json
from cheetah_jax.optim.second_order import interior_point as ip
from cheetah_jax.optim.second_order import kkt_banded, stages
from cheetah_jax.program import Problem
from cheetah_jax.relaxed.second_order import fixed_contact, staged
from cheetah_jax.robot import resolve_plan_config

jax.config.update("jax_enable_x64", True)  # as the solvers run (cheetah_jax.solvers.fixed_schedule, .relaxed)

KEYS = {"config": str, "sets": list, "schedule": str, "repeats": int, "out": str}


def median_seconds(function, args, repeats: int) -> float:
    """The median wall time of ``repeats`` calls of a jitted ``function(*args)`` (after one warm-up call)."""
    jax.block_until_ready(function(*args))
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        jax.block_until_ready(function(*args))
        times.append(time.perf_counter() - started)
    return float(np.median(times))


def parts(nlp: ip.StagedNlp, params, lower, upper, x, y, lam, slack) -> dict:
    """The parts of one iteration as ``name: (jitted function, args, calls per iteration)``."""
    st, me = nlp.structure, nlp.n_equalities
    bounds = ip._bounds(lower, upper, ip.IpOptions())
    cons = lambda z: nlp.constraints(z, params)  # noqa: E731

    def lagrangian_gradient(z):
        def lagrangian(v):
            c = cons(v)
            return nlp.objective(v, params) + jnp.dot(c[:me], y) + jnp.dot(c[me:], lam)
        return jax.grad(lagrangian)(z)

    weights = jnp.concatenate([jnp.full(me, 1e8), lam / slack])
    _, jac = jax.jit(lambda z: stages.jacobian_blocks(st, cons, z))(x)
    hess = jax.jit(lambda z: stages.hessian_blocks(st, lagrangian_gradient, z))(x)
    matrix = stages.add_normal_matrix(hess, st, jac, weights)
    # A diagonal shift large enough to factor (the timing does not depend on the values; fixed variables, which
    # the solver masks to identity rows, would leave the matrix singular)
    matrix = matrix._replace(diag=matrix.diag + 1e6 * jnp.eye(st.stage_size),
                             corner=matrix.corner + 1e6 * jnp.eye(st.n_globals))
    factor, ok = jax.jit(kkt_banded.factor)(matrix)
    if not bool(ok):
        raise RuntimeError("the shifted Newton matrix did not factor: raise the shift")
    k = st.n_stages * st.stage_size
    rhs = jnp.ones(st.n_vars)
    return {
        "objective value and gradient": (jax.jit(jax.value_and_grad(nlp.objective)), (x, params), 1),
        "constraints and Jacobian blocks": (jax.jit(lambda z: stages.jacobian_blocks(st, cons, z)), (x,), 1),
        "Hessian blocks of the Lagrangian": (jax.jit(lambda z: stages.hessian_blocks(st, lagrangian_gradient, z)),
                                             (x,), 1),
        "normal matrix J^T W J": (jax.jit(lambda h, j, w: stages.add_normal_matrix(h, st, j, w)),
                                  (hess, jac, weights), 1),
        "block Cholesky": (jax.jit(kkt_banded.factor), (matrix,), 1),
        "solves with the factor": (jax.jit(lambda f, r: kkt_banded.solve(f, r[:k].reshape(st.n_stages, -1), r[k:])),
                                   (factor, rhs), 2),
        "J v and J^T u products": (jax.jit(lambda j, v, u: (stages.jacobian_times(st, j, v),
                                                            stages.jacobian_transpose_times(st, j, u))),
                                   (jac, rhs, jnp.ones(st.n_rows)), 4),
        "merit (one line-search trial)": (jax.jit(lambda z, s: ip._merit(nlp, bounds, params, z, s, 0.1, 1e-8)),
                                          (x, slack), 1),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", help="benchmark config (TOML), e.g. configs/bench_iteration.toml")
    args = parser.parse_args(argv)
    try:
        bench = load_flat_config(args.config, KEYS)
        cfg = resolve_plan_config(load_plan_config(bench["config"], bench["sets"]))
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    problem = Problem.from_config(cfg)
    schedule = program.parse_sequence(bench["schedule"])
    fcp = staged.fixed_program(problem)
    solver, _ = fixed_contact.compiled_batch_solver(fcp, 1, fixed_contact.FIXED_CONTACT_OPTIONS)
    inputs = fixed_contact.batch_inputs(fcp, problem, schedule[None])
    sol = jax.block_until_ready(solver(*inputs))
    iterations = int(sol.stats.iterations[0])
    whole = median_seconds(solver, inputs, max(3, bench["repeats"] // 20))
    problems, _, contacts, lower, upper, _ = inputs
    params = staged.FixedParams(jax.tree.map(lambda a: a[0], problems), contacts[0])
    x, state = sol.value[0], jax.tree.map(lambda a: a[0], sol.state)
    rows = []
    for name, (function, fargs, calls) in parts(fcp.nlp, params, lower[0], upper[0], x, state.y, state.lam,
                                                 state.slack).items():
        seconds = median_seconds(function, fargs, bench["repeats"])
        rows.append({"part": name, "ms_per_call": 1e3 * seconds, "calls_per_iteration": calls,
                     "ms_per_iteration": 1e3 * seconds * calls})
    st = fcp.nlp.structure
    result = {"schedule": bench["schedule"], "grid": f"{problem.n_phases} x {problem.knots_per_phase}",
              "variables": st.n_vars, "rows": st.n_rows, "stages": st.n_stages, "stage_size": st.stage_size,
              "globals": st.n_globals, "iterations": iterations, "converged": int(sol.status[0]) == 0,
              "whole_solve_ms": 1e3 * whole, "ms_per_iteration": 1e3 * whole / max(iterations, 1),
              "parts": rows, "sum_of_parts_ms": sum(r["ms_per_iteration"] for r in rows),
              "load_average_end": os.getloadavg()}
    run_dir = new_recorded_run(bench["out"], "iteration", bench)
    write_json(run_dir / "iteration.json", result)
    lines = [f"# One interior-point iteration, {bench['config']} {bench['sets']}, schedule {bench['schedule']}", "",
             f"{st.n_vars} variables, {st.n_rows} rows, {st.n_stages} stages of {st.stage_size} + {st.n_globals} "
             f"globals; {iterations} iterations, {result['whole_solve_ms']:.1f} ms the solve, "
             f"**{result['ms_per_iteration']:.2f} ms an iteration**; load average at the end "
             f"{', '.join(f'{v:.2f}' for v in result['load_average_end'])}.", "",
             "| part | ms a call | calls an iteration | ms an iteration |", "|---|---:|---:|---:|"]
    lines += [f"| {r['part']} | {r['ms_per_call']:.3f} | {r['calls_per_iteration']} | {r['ms_per_iteration']:.3f} |"
              for r in rows]
    lines += [f"| **sum of the parts** | | | **{result['sum_of_parts_ms']:.3f}** |", ""]
    atomic_write_text(run_dir / "table.md", "\n".join(lines))
    print("\n".join(lines))
    print(f"wrote {run_dir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
