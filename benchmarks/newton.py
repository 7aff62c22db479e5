"""Benchmark of the JAX interior point on fixed-contact NLPs (issue #12), written to ``results/newton/``.

    PYTHONPATH=. python benchmarks/newton.py [--config configs/translate.toml] [--out results/newton]

On ``configs/translate.toml`` (4 phases x 10 knots, 256 contact sequences) it measures, in one run:

(a) compile time of the batched solver (``lower().compile()``), in a fresh process and in a second one that
    finds JAX's persistent compilation cache filled by the first;
(b) one fixed-contact solve after compile, against Ipopt (``solvers.nlp.solve_fixed_contacts``) on the same
    sequence in the same run;
(c) all sequences in batched calls of 64 (``fixed_contact.batch_solver``: one compiled call per 64, the
    schedules solved one after another inside it, see its ``lanes``):
    wall time, number certified by the verifier, best cost and sequence, against the committed Ipopt
    enumeration table (``results/plans/translate/enumerate/plan.json``);
(d) on every sequence Ipopt certified there, the JAX cost relative to Ipopt's;
(e) solves per second at batch 64.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BATCH = 64
BEST_SEQUENCE = "D..D"


def _load_average() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def _setup(config: str, cache_dir: str):
    import jax

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_compilation_cache_dir", cache_dir)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    from cheetah_jax import program
    from cheetah_jax.config import load_plan_config
    from cheetah_jax.robot import resolve_plan_config

    cfg = resolve_plan_config(load_plan_config(config))
    return cfg, program.Problem.from_config(cfg)


def _compile_only(config: str, cache_dir: str, options) -> dict:
    """Build the program and compile the batch-64 solver ahead of time (``lower().compile()``)."""
    tic = time.perf_counter()
    cfg, problem = _setup(config, cache_dir)
    from cheetah_jax.relaxed.second_order import fixed_contact as fc
    from cheetah_jax.solvers.enumerate import all_schedules

    fcp = fc.fixed_contact_program(problem)
    build = time.perf_counter() - tic
    inputs = fc.batch_inputs(fcp, problem, all_schedules(problem.n_phases)[:BATCH])
    tic = time.perf_counter()
    fc.batch_solver(fcp, options).lower(*inputs).compile()
    return {"build_s": build, "compile_s": time.perf_counter() - tic}


def main(argv=None) -> None:
    from cheetah_jax.optim.second_order.interior_point import IpOptions
    from cheetah_jax.relaxed.second_order.fixed_contact import FIXED_CONTACT_OPTIONS

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "translate.toml"))
    parser.add_argument("--out", default=str(ROOT / "results" / "newton"))
    parser.add_argument("--cache", default="/tmp/cheetah_jax_cache/newton")
    parser.add_argument("--max-iter", type=int, default=200)
    parser.add_argument("--mu-init", type=float, default=FIXED_CONTACT_OPTIONS.mu_init)
    parser.add_argument("--compile-only", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    options = IpOptions(max_iter=args.max_iter, mu_init=args.mu_init)
    if args.compile_only:
        print(json.dumps(_compile_only(args.config, args.cache, options)))
        return

    import shutil

    shutil.rmtree(args.cache, ignore_errors=True)
    report: dict = {"command": " ".join(["python", "benchmarks/newton.py"] + (argv or sys.argv[1:])),
                    "config": os.path.relpath(args.config, ROOT), "batch": BATCH, "max_iter": args.max_iter,
                    "mu_init": args.mu_init,
                    "load_average_start": _load_average()}

    # (a) compile, first process (fills the persistent cache) and second process (reads it)
    def compile_process() -> dict:
        out = subprocess.run([sys.executable, __file__, "--compile-only", "--config", args.config, "--cache",
                              args.cache, "--max-iter", str(args.max_iter), "--mu-init", str(args.mu_init)],
                             capture_output=True, text=True,
                             check=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
        return json.loads(out.stdout.strip().splitlines()[-1])

    report["compile_first_process"] = compile_process()
    report["compile_second_process"] = compile_process()
    report["load_average_after_compile"] = _load_average()

    import jax
    import numpy as np

    cfg, problem = _setup(args.config, args.cache)
    from cheetah_jax import program
    from cheetah_jax.optim.solution import OptimStatus
    from cheetah_jax.relaxed.second_order import fixed_contact as fc
    from cheetah_jax.solvers import nlp
    from cheetah_jax.solvers.enumerate import all_schedules

    fcp = fc.fixed_contact_program(problem)
    schedules = all_schedules(problem.n_phases)
    labels = [program.sequence_label(s) for s in schedules]

    # (b) one solve after compile, against Ipopt on the same sequence
    best = program.parse_sequence(BEST_SEQUENCE)
    single = fc.batch_solver(fcp, options)
    fc.solve_schedules(fcp, problem, [best], single)
    times = []
    for _ in range(5):
        tic = time.perf_counter()
        one = fc.solve_schedules(fcp, problem, [best], single)
        times.append(time.perf_counter() - tic)
    casadi_nlp = nlp.build_nlp(problem)
    ipopt = nlp.ipopt(casadi_nlp)
    bounds = program.variable_bounds(problem)
    ipopt_times, ipopt_result = [], None
    for _ in range(3):
        ipopt_result = nlp.solve_fixed_contacts(ipopt, casadi_nlp, problem, bounds, best)
        ipopt_times.append(ipopt_result.solve_time_s)
    report["single_solve"] = {
        "sequence": BEST_SEQUENCE, "jax_time_s_median": float(np.median(times)), "jax_times_s": times,
        "jax_cost": float(one.cost[0]), "jax_status": OptimStatus(int(one.status[0])).name,
        "jax_iterations": int(one.iterations[0]), "jax_certified": fc.certify(problem, one)[0].ok,
        "ipopt_time_s_median": float(np.median(ipopt_times)), "ipopt_cost": ipopt_result.objective,
        "ipopt_iterations": ipopt_result.iterations, "ipopt_status": ipopt_result.return_status,
        "load_average": _load_average()}

    # (c) every sequence, in batched calls of BATCH
    solver = fc.batch_solver(fcp, options)
    fc.solve_schedules(fcp, problem, schedules[:BATCH], solver)  # compile outside the timing
    rows, chunk_times = [], []
    tic_all = time.perf_counter()
    for start in range(0, len(schedules), BATCH):
        tic = time.perf_counter()
        result = fc.solve_schedules(fcp, problem, schedules[start:start + BATCH], solver)
        chunk_times.append(time.perf_counter() - tic)
        for i, check in enumerate(fc.certify(problem, result)):
            rows.append({"sequence": labels[start + i], "status": OptimStatus(int(result.status[i])).name,
                         "iterations": int(result.iterations[i]), "cost": float(result.cost[i]),
                         "violation": float(result.violation[i]), "certified": bool(check.ok),
                         "max_violation": float(check.max_violation)})
    wall_all = time.perf_counter() - tic_all
    certified = [r for r in rows if r["certified"]]
    best_row = min(certified, key=lambda r: r["cost"]) if certified else None
    report["all_sequences"] = {
        "n_sequences": len(rows), "wall_s_including_verification": wall_all, "solve_s_per_chunk": chunk_times,
        "solve_s": float(sum(chunk_times)), "n_certified": len(certified),
        "n_converged": sum(r["status"] == "CONVERGED" for r in rows),
        "n_max_iterations": sum(r["status"] == "MAX_ITERATIONS" for r in rows),
        "converged_but_rejected": [r["sequence"] for r in rows if r["status"] == "CONVERGED" and not r["certified"]],
        "best_sequence": best_row and best_row["sequence"], "best_cost": best_row and best_row["cost"],
        "max_iterations_in_a_chunk": [max(r["iterations"] for r in rows[i:i + BATCH])
                                      for i in range(0, len(rows), BATCH)],
        "load_average": _load_average(), "table": rows}

    # (d) against the committed Ipopt enumeration
    table = json.loads((ROOT / "results/plans/translate/enumerate/plan.json").read_text())["solver"]["table"]
    ipopt_certified = {r["sequence"]: r["cost"] for r in table if r["verified"]}
    jax_by_label = {r["sequence"]: r for r in rows}
    comparison = []
    for label, ipopt_cost in sorted(ipopt_certified.items(), key=lambda kv: kv[1]):
        r = jax_by_label[label]
        comparison.append({"sequence": label, "ipopt_cost": ipopt_cost, "jax_cost": r["cost"],
                           "jax_certified": r["certified"], "relative": (r["cost"] - ipopt_cost) / ipopt_cost})
    ok = [c for c in comparison if c["jax_certified"] and c["relative"] <= 1e-4]
    report["against_ipopt_table"] = {
        "ipopt_certified": len(ipopt_certified), "ipopt_best_sequence": min(ipopt_certified, key=ipopt_certified.get),
        "ipopt_best_cost": min(ipopt_certified.values()), "jax_certified_within_1e-4": len(ok),
        "worst_relative": max((c["relative"] for c in comparison if c["jax_certified"]), default=None),
        "jax_certified_not_ipopt": sorted(set(r["sequence"] for r in certified) - set(ipopt_certified)),
        "sequences": comparison}

    # (e) solves per second at batch 64
    report["throughput_batch64"] = {"solves_per_s": BATCH * len(chunk_times) / sum(chunk_times),
                                    "chunk_s": chunk_times}
    report["load_average_end"] = _load_average()
    report["device"] = str(jax.devices()[0]) + f", {os.cpu_count()} CPU cores (shared)"
    _write(Path(args.out), report)


def _write(out: Path, report: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "newton.json").write_text(json.dumps(report, indent=1) + "\n")
    single, every, table = report["single_solve"], report["all_sequences"], report["against_ipopt_table"]
    first, second = report["compile_first_process"], report["compile_second_process"]
    lines = [
        "# JAX interior point on fixed-contact NLPs (issue #12)", "",
        f"Made by `{report['command']}` on {report['device']}; load average (1, 5, 15 min) at start "
        f"{report['load_average_start']}, at end {report['load_average_end']} (the machine is shared: other "
        "engineers' jobs ran beside this one).", "",
        "| what | measured | target |", "|---|---|---|",
        f"| compile, batch {report['batch']}, fresh process | {first['compile_s']:.1f} s "
        f"(+ {first['build_s']:.1f} s building the program) | <= 30 s |",
        f"| compile, second process (persistent cache) | {second['compile_s']:.1f} s | <= 5 s |",
        f"| one solve after compile ({single['sequence']}) | {1e3 * single['jax_time_s_median']:.0f} ms, "
        f"{single['jax_iterations']} iterations, cost {single['jax_cost']:.6f}, certified {single['jax_certified']}; "
        f"Ipopt {1e3 * single['ipopt_time_s_median']:.0f} ms, {single['ipopt_iterations']} iterations, "
        f"cost {single['ipopt_cost']:.6f} | <= 40 ms |",
        f"| all {every['n_sequences']} sequences, batches of {report['batch']} | {every['solve_s']:.1f} s solving "
        f"({every['wall_s_including_verification']:.1f} s with verification); {every['n_certified']} certified; "
        f"best {every['best_sequence']} {every['best_cost']:.5f} | <= 20 s; Ipopt table: "
        f"{table['ipopt_certified']} certified, best {table['ipopt_best_sequence']} {table['ipopt_best_cost']:.5f} |",
        f"| Ipopt-certified sequences certified by JAX within 1e-4 relative (or lower) | "
        f"{table['jax_certified_within_1e-4']} / {table['ipopt_certified']}, worst relative "
        f"{table['worst_relative']:.1e} | all |",
        f"| solves per second at batch {report['batch']} | "
        f"{report['throughput_batch64']['solves_per_s']:.1f} | >= 100 |",
        "", *_notes(report), "",
        "`newton.json` holds every number, the per-sequence table and the load averages.", ""]
    (out / "README.md").write_text("\n".join(lines))


def _notes(report: dict) -> list[str]:
    """Where the time goes, from the per-sequence table."""
    rows = report["all_sequences"]["table"]
    certified = [r["iterations"] for r in rows if r["certified"]]
    others = [r["iterations"] for r in rows if not r["certified"]]
    total = sum(certified) + sum(others)
    per_iteration = 1e3 * report["all_sequences"]["solve_s"] / max(total, 1)
    worse = [c for c in report["against_ipopt_table"]["sequences"] if c["relative"] > 1e-4]
    lines = [
        "## Where the time goes",
        f"- {total} interior-point iterations for the {len(rows)} sequences, {per_iteration:.2f} ms each "
        f"(one schedule at a time; on this CPU a vmapped batch runs until its slowest member stops and its lanes "
        f"share no work, so `lanes=1` is the default);",
        f"- the {len(certified)} certified sequences took {sum(certified)} iterations (mean "
        f"{sum(certified) / max(len(certified), 1):.0f}); the {len(others)} others "
        f"{sum(others)} (mean {sum(others) / max(len(others), 1):.0f}) before the line search stalled with the "
        "constraints violated (INFEASIBLE) -- most of the enumeration's time is spent proving schedules infeasible "
        "(Ipopt needed 65-316 iterations for those, restoration included).",
    ]
    if worse:
        lines.append("- sequences where the JAX plan is certified but costs more than Ipopt's (another local "
                     "optimum of the nonconvex NLP from the same guess): "
                     + ", ".join(f"{c['sequence']} {c['relative']:+.1%}" for c in worse) + ".")
    return lines


if __name__ == "__main__":
    main()
