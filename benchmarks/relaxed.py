"""Benchmark of the relaxed planner (issue 4, item 6): time, cost and certified success against its peers.

Three parts, all on the same resolved configs and written to ``results/relaxed/<run id>/``:

1. **Standard tasks**: the relaxed planner (compile time, time from the compiled batch to a certified plan,
   cost, certified starts) side by side with the peers of ``peers`` (the Ipopt peer on the same relaxed program
   and homotopy; SCIP on the exact program) under ``peer_time_limit``. The cost gap is against the best
   certified exact plan of the run (SCIP or enumeration), when there is one.
2. **Throughput**: certified plans per second for batches of ``throughput_batches`` random tasks, each with one
   schedule start, solved in one compiled call vmapped over tasks (compile time reported apart).
3. **Success rate**: ``random_tasks`` random translate tasks with ``random_starts`` starts each, in one compiled
   call; a task succeeds when its best candidate passes the verifier.

    python benchmarks/relaxed.py configs/bench_relaxed.toml
    python benchmarks/relaxed.py --plot results/relaxed/<run id>   # success.png from a finished run
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

from cheetah_jax.config import ConfigError, load_flat_config, load_plan_config  # noqa: E402
from cheetah_jax.io import atomic_write_text, new_run_dir, provenance, write_json  # noqa: E402
from cheetah_jax.plan import make_plan, save_plan  # noqa: E402
from cheetah_jax.program import Problem  # noqa: E402
from cheetah_jax.relaxed import planner, search  # noqa: E402
from cheetah_jax.robot import resolve_plan_config  # noqa: E402
from cheetah_jax.solvers.output import SolverReport  # noqa: E402
from cheetah_jax.solvers.run import run_solver  # noqa: E402
from cheetah_jax.solvers import relaxed as relaxed_solver  # noqa: E402
from cheetah_jax.verify import DEFAULT_TOL  # noqa: E402

KEYS = {"tasks": list, "peers": list, "peer_time_limit": float, "throughput_task": str, "throughput_batches": list,
        "random_tasks": int, "random_starts": int, "random_distance": list, "random_duration": list, "seed": int,
        "out": str}
EXACT = ("scip", "enumerate")


def load_bench_config(path: str) -> dict:
    return load_flat_config(path, KEYS)


def random_task_configs(base: str, count: int, distance, duration, seed: int):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        d, t = rng.uniform(*distance), rng.uniform(*duration)
        cfg = resolve_plan_config(load_plan_config(base, [f"task.distance={d:.6f}", f"task.duration={t:.6f}"]))
        out.append((cfg, Problem.from_config(cfg)))
    return out


def standard_tasks(bench: dict, run_dir: Path) -> list[dict]:
    rows = []
    for task in bench["tasks"]:
        name = Path(task).stem
        cfg = resolve_plan_config(load_plan_config(task, [f"solver.seed={bench['seed']}"]))
        problem = Problem.from_config(cfg)
        started = time.perf_counter()
        out = relaxed_solver.solve(problem, cfg.solver, None, DEFAULT_TOL)
        wall = time.perf_counter() - started
        details = out.details
        row = {"task": name, "solver": "relaxed", "status": out.status.value,
               "objective": out.objective, "compile_time_s": out.compile_time_s,
               "time_to_certified_s": details["batch_time_s"] + details["verify_time_s"],
               "batch_time_s": details["batch_time_s"], "wall_time_s": wall,
               "certified_starts": f"{details['certified']}/{len(details['starts'])}"}
        rows.append(row)
        if out.variables is not None:
            save_plan(run_dir / "plans" / f"{name}__relaxed.json",
                      make_plan(cfg, out.variables, out.status.value, out.objective,
                                SolverReport.of("relaxed", wall, out)))
        print(f"{name} relaxed: {row}", flush=True)
        for peer in bench["peers"]:
            peer_cfg = dataclasses.replace(cfg, solver=dataclasses.replace(
                cfg.solver, name=peer, time_limit=bench["peer_time_limit"]))
            plan = run_solver(peer_cfg)
            save_plan(run_dir / "plans" / f"{name}__{peer}.json", plan)
            rows.append({"task": name, "solver": peer, "status": plan.status, "objective": plan.objective,
                         "compile_time_s": None, "time_to_certified_s": plan.solver.solve_time_s,
                         "verified": plan.solver.verification.ok, "gap": plan.solver.gap,
                         "certified_starts": (f"{plan.solver.details['certified']}/{plan.solver.details['starts_run']}"
                                              if "certified" in plan.solver.details else None)})
            print(f"{name} {peer}: {rows[-1]}", flush=True)
        exact = [r["objective"] for r in rows if r["task"] == name and r["solver"] in EXACT and r.get("verified")]
        for r in rows:
            if r["task"] == name and exact and r["objective"] is not None:
                r["gap_to_best_exact"] = (r["objective"] - min(exact)) / min(exact)
    return rows


def throughput(bench: dict) -> list[dict]:
    rows = []
    largest = max(bench["throughput_batches"])
    tasks = random_task_configs(bench["throughput_task"], largest, bench["random_distance"],
                                bench["random_duration"], bench["seed"] + 1)
    options = tasks[0][0].solver.relaxed
    for batch in bench["throughput_batches"]:
        mine = tasks[:batch]
        prepared = [search.prepare(problem, dataclasses.replace(options, starts=2), bench["seed"])
                    for _, problem in mine]
        for p in prepared:
            p.starts = p.starts[1:]  # the schedule start only
        args = (search.stack_trees([problem for _, problem in mine]), search.stack_trees([p.scale for p in prepared]),
                search.stack_trees([p.box for p in prepared]), np.stack([p.starts for p in prepared]))
        pattern = search.constraint_pattern(mine[0][1], prepared[0].scale, prepared[0].starts[0])
        settings = planner.settings_from_options(options)
        compiled, compile_time = search.compiled_batch(planner.solve_tasks, mine[0][1].structure, args,
                                                       pattern, settings)
        started = time.perf_counter()
        candidates = jax.block_until_ready(compiled(*args))
        certified = sum(
            search.certify(task, jax.tree.map(lambda a: a[t], candidates))[0] is not None
            for t, task in enumerate(prepared))
        elapsed = time.perf_counter() - started
        rows.append({"batch": batch, "compile_time_s": compile_time, "time_s": elapsed, "certified": certified,
                     "certified_per_s": certified / elapsed, "solves_per_s": batch / elapsed})
        print(f"throughput: {rows[-1]}", flush=True)
    return rows


def success_rate(bench: dict) -> dict:
    tasks = random_task_configs(bench["throughput_task"], bench["random_tasks"], bench["random_distance"],
                                bench["random_duration"], bench["seed"] + 2)
    options = dataclasses.replace(tasks[0][0].solver.relaxed, starts=bench["random_starts"])
    started = time.perf_counter()
    results, report = search.plan_tasks([problem for _, problem in tasks], options, bench["seed"])
    elapsed = time.perf_counter() - started
    per_task = [{"distance": cfg.task.distance, "duration": cfg.task.duration,
                 "certified": best is not None, "objective": None if best is None else best.objective}
                for (cfg, _), best in zip(tasks, results)]
    out = {"tasks": len(tasks), "starts": bench["random_starts"], "certified": sum(r["certified"] for r in per_task),
           "wall_time_s": elapsed, **report, "per_task": per_task}
    out["success_rate"] = out["certified"] / out["tasks"]
    print(f"success: {out['certified']}/{out['tasks']} ({elapsed:.0f} s)", flush=True)
    return out


def fmt(value, spec=".4g"):
    return "-" if value is None else (format(value, spec) if isinstance(value, float) else str(value))


def markdown(standard, rates, success) -> str:
    lines = ["## Standard tasks", "",
             "| task | solver | status | cost | gap to best exact | compile (s) | time to certified (s) | certified starts |",
             "|---|---|---|---|---|---|---|---|"]
    for r in standard:
        lines.append(f"| {r['task']} | {r['solver']} | {r['status']} | {fmt(r['objective'], '.5f')} | "
                     f"{fmt(r.get('gap_to_best_exact'), '.2%')} | {fmt(r['compile_time_s'], '.1f')} | "
                     f"{fmt(r['time_to_certified_s'], '.2f')} | {fmt(r.get('certified_starts'))} |")
    lines += ["", "## Throughput (tasks per compiled call, one schedule start each)", "",
              "| batch | compile (s) | time (s) | certified | certified plans/s | solves/s |", "|---|---|---|---|---|---|"]
    for r in rates:
        lines.append(f"| {r['batch']} | {r['compile_time_s']:.1f} | {r['time_s']:.2f} | {r['certified']} | "
                     f"{r['certified_per_s']:.2f} | {r['solves_per_s']:.2f} |")
    lines += ["", f"## Success rate: {success['certified']}/{success['tasks']} random translate tasks certified "
              f"({success['success_rate']:.0%}), {success['starts']} starts each, one compiled call "
              f"(compile {success['compile_time_s']:.1f} s, batch {success['batch_time_s']:.1f} s)", ""]
    return "\n".join(lines)


def plot_success(run_dir: Path) -> Path:
    """Random tasks in the (distance, duration) plane: certified ones coloured by cost, failures as crosses."""
    import json

    import matplotlib.pyplot as plt

    from cheetah_jax.plots import save_figure

    rows = json.loads((run_dir / "success.json").read_text())["per_task"]
    ok = [r for r in rows if r["certified"]]
    failed = [r for r in rows if not r["certified"]]
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=120)
    points = ax.scatter([r["distance"] for r in ok], [r["duration"] for r in ok], c=[r["objective"] for r in ok],
                        cmap="viridis", s=36, label=f"certified ({len(ok)})")
    ax.scatter([r["distance"] for r in failed], [r["duration"] for r in failed], marker="x", c="red", s=48,
               label=f"no certified plan ({len(failed)})")
    fig.colorbar(points, ax=ax, label="cost of the certified plan")
    ax.set_xlabel("distance (m)")
    ax.set_ylabel("duration (s)")
    ax.set_title("Relaxed planner on random translate tasks")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, run_dir / "success.png")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", nargs="?", help="benchmark config (TOML)")
    parser.add_argument("--plot", type=Path, metavar="RUN_DIR", help="only plot a finished run")
    args = parser.parse_args(argv)
    if args.plot:
        print(f"wrote {plot_success(args.plot)}")
        return 0
    if args.config is None:
        parser.error("give a benchmark config, or --plot RUN_DIR")
    try:
        bench = load_bench_config(args.config)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    run_dir = new_run_dir(Path(bench["out"]), "relaxed")
    write_json(run_dir / "config.json", {"bench": bench, "config_file": args.config})
    write_json(run_dir / "provenance.json", provenance())
    standard = standard_tasks(bench, run_dir)
    write_json(run_dir / "standard.json", standard)
    rates = throughput(bench)
    write_json(run_dir / "throughput.json", rates)
    success = success_rate(bench)
    write_json(run_dir / "success.json", success)
    atomic_write_text(run_dir / "table.md", markdown(standard, rates, success))
    plot_success(run_dir)
    print(f"wrote {run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
