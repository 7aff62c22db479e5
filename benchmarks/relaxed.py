"""Benchmark of the relaxed planner: time, cost and certified success, second order against first order and peers.

Three parts, all on the same resolved configs and written to ``results/relaxed/<run id>/``:

1. **Standard tasks**: every variant of ``variants`` (``newton``: interior-point stages and schedule search;
   ``newton_scholtes``: the same with the Scholtes continuation; ``lbfgs``: the first-order homotopy and polish)
   with its compile time, time from the compiled programs to a certified plan and cost, side by side with the
   peers of ``peers`` (the Ipopt peer on the same relaxed program and homotopy; SCIP, enumeration on the exact
   program) under ``peer_time_limit``. The cost gap is against the best certified exact plan of the run.
2. **Throughput**: certified plans per second for batches of ``throughput_batches`` random translate tasks,
   ``throughput_starts`` starts each, after compile, for each of ``throughput_variants``: the Newton pipeline plans the tasks one after another on
   one compiled program (the task's numbers are traced), the first-order one in one call vmapped over tasks.
3. **Success rate**: ``random_tasks`` random tasks drawn evenly from translate, periodic and slope tasks
   (seeded), planned by the first variant with ``random_starts`` starts; a task succeeds when its best candidate
   passes the verifier.
4. **Quality against enumeration**: on every grid of ``quality_grids`` (``[phases, knots]``, or
   ``[phases, knots, tasks]``; ``quality_tasks`` tasks by default), seeded random tasks (translate, periodic and
   slope in turn) planned by the first variant with ``quality_starts`` starts (and the overrides ``quality_sets``,
   e.g. ``solver.relaxed.search_stall_window=25``) and by the JAX enumeration of every schedule
   (``solver.enumerate.backend = "jax"``, limit ``quality_time_limit``), both in this process (each structure
   compiled once, its compile reported apart). Per task: the cost ratio relaxed / enumeration's best, both
   schedules and their Hamming distance, whether the relaxed schedule was shown a one-flip local optimum, the
   fixed-contact solves and both times (the planner's whole call, its compile, and its solving: the homotopy's and
   the search's solves, without compiling or the first call's analysis of a new structure), every schedule's
   certified cost by enumeration, and how the search met
   the best schedule (never solved, or solved with which verdict; the cheapest certified one-flip neighbour of
   the returned schedule). Per grid: the share within 1 %, above 5 %, and the worst ratio (issue 23's targets:
   within 1 % on at least 90 %, never above 5 %), the share within 1 % before the search's restarts, the mean
   solves. ``quality_reference`` (finished runs' ``quality.json`` files, or ``[]``) reuses their enumeration of
   the same tasks (valid while the program is unchanged: the planner does not change it); ``quality_skip``
   leaves out each grid's first tasks (to extend a finished run with the next seeded tasks); ``quality_first``
   (task indices in a grid) runs those tasks before the others, e.g. the ones an earlier run missed.

5. **Early stop of infeasible solves** (issue 23, item 5): for each stall window of ``early_stop_windows``
   (``solver.relaxed.search_stall_window``; 0 = off) the relaxed planner on ``throughput_task`` (cost, schedules
   solved, the search's interior-point iterations, how each solve ended) and, on the first ``early_stop_tasks``
   tasks of the first quality grid, every schedule's fixed-contact NLP as the enumeration solves it, with that
   window, against the first window of the list (the certified schedules lost or gained, the largest change of
   a certified cost, the best cost, the iterations): a window must not stop a solve that would have certified.

    python benchmarks/relaxed.py configs/bench_relaxed.toml
    python benchmarks/relaxed.py configs/bench_relaxed.toml --parts success   # some parts only
    python benchmarks/relaxed.py --plot results/relaxed/<run id>   # success.png from a finished run
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

from cheetah_jax.config import ConfigError, load_flat_config, load_plan_config  # noqa: E402
from cheetah_jax.io import atomic_write_text, new_recorded_run, write_json  # noqa: E402
from cheetah_jax.plan import make_plan, save_plan  # noqa: E402
from cheetah_jax import program  # noqa: E402
from cheetah_jax.program import Problem  # noqa: E402
from cheetah_jax.relaxed import search  # noqa: E402
from cheetah_jax.robot import resolve_plan_config  # noqa: E402
from cheetah_jax.solvers.output import SolverReport  # noqa: E402
from cheetah_jax.solvers.run import run_solver  # noqa: E402
from cheetah_jax.solvers import enumerate as enumerate_solver, relaxed as relaxed_solver  # noqa: E402
from cheetah_jax.verify import DEFAULT_TOL  # noqa: E402

KEYS = {"tasks": list, "variants": list, "throughput_variants": list, "peers": list, "peer_time_limit": float, "throughput_task": str,
        "throughput_batches": list, "throughput_starts": int, "random_tasks": int, "random_starts": int,
        "random_distance": list, "random_duration": list, "random_speed": list, "random_slope_deg": list,
        "quality_grids": list, "quality_tasks": int, "quality_sets": list, "quality_starts": int, "quality_time_limit": float,
        "quality_reference": list, "quality_skip": int, "quality_first": list,
        "early_stop_windows": list, "early_stop_tasks": int, "seed": int, "out": str}
EXACT = ("scip", "enumerate")
VARIANTS = {"newton": {"inner": "newton"}, "newton_scholtes": {"inner": "newton", "continuation": "scholtes"},
            "lbfgs": {"inner": "lbfgs"}}


def load_bench_config(path: str) -> dict:
    return load_flat_config(path, KEYS)


def random_task_configs(base: str, count: int, distance, duration, seed: int, kinds=("translate",), speed=(0.5, 2.0),
                        slope_deg=(-8.0, 8.0), grid: tuple[int, int] | None = None, extra: tuple[str, ...] = ()):
    """``count`` seeded random tasks on ``base``'s grid (or ``grid``, phases x knots per phase), kinds in turn:
    translate (distance, duration), periodic (speed, 0.6 s period) and slope (a translate task on a slope, its
    angle one of ``slope_deg``); ``extra`` overrides (``section.key=value``) apply to every task."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        kind = kinds[i % len(kinds)]
        d, t = rng.uniform(*distance), rng.uniform(*duration)
        sets = [f"task.distance={d:.6f}", f"task.duration={t:.6f}"]
        sets += [] if grid is None else [f"grid.phases={grid[0]}", f"grid.knots_per_phase={grid[1]}"]
        if kind == "periodic":
            sets = sets[2:] + ["task.kind='periodic'", f"task.speed={rng.uniform(*speed):.6f}", "task.duration=0.6",
                               "grid.max_phase_duration=0.4"]
        elif kind == "slope":  # an angle is part of the compiled program's structure: a few distinct ones
            sets += ["terrain.kind='slope'", f"terrain.angle_deg={rng.choice(slope_deg):g}"]
        cfg = resolve_plan_config(load_plan_config(base, sets + list(extra)))
        out.append((cfg, Problem.from_config(cfg)))
    return out


def variant_options(options, variant: str, **changes):
    if variant not in VARIANTS:
        raise ConfigError(f"variants: '{variant}' is unknown; known: {sorted(VARIANTS)}")
    return dataclasses.replace(options, **VARIANTS[variant], **changes)


def standard_tasks(bench: dict, run_dir: Path) -> list[dict]:
    rows = []
    for task in bench["tasks"]:
        name = Path(task).stem
        cfg = resolve_plan_config(load_plan_config(task, [f"solver.seed={bench['seed']}"]))
        problem = Problem.from_config(cfg)
        for variant in bench["variants"]:
            options = dataclasses.replace(cfg.solver, relaxed=variant_options(cfg.solver.relaxed, variant))
            started = time.perf_counter()
            out = relaxed_solver.solve(problem, options, None, DEFAULT_TOL)
            wall = time.perf_counter() - started
            details = out.details
            candidates = details.get("schedules", details.get("starts", []))
            row = {"task": name, "solver": f"relaxed ({variant})", "status": out.status.value,
                   "objective": out.objective, "compile_time_s": out.compile_time_s,
                   "time_to_certified_s": details.get("batch_time_s", 0.0) + details.get("verify_time_s", 0.0),
                   "batch_time_s": details.get("batch_time_s"), "wall_time_s": wall, "verified": out.variables is not None,
                   "certified_starts": f"{details.get('certified', 0)}/{len(candidates)}"}
            rows.append(row)
            if out.variables is not None:
                save_plan(run_dir / "plans" / f"{name}__relaxed_{variant}.json",
                          make_plan(cfg, out.variables, out.status.value, out.objective,
                                    SolverReport.of("relaxed", wall, out)))
            print(f"{name} relaxed ({variant}): {row}", flush=True)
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
    for variant in bench["throughput_variants"]:
        options = variant_options(tasks[0][0].solver.relaxed, variant, starts=bench["throughput_starts"])
        if options.inner == "newton":
            search.plan(tasks[0][1], options, bench["seed"])  # compile outside the timing
        for batch in bench["throughput_batches"]:
            problems = [problem for _, problem in tasks[:batch]]
            started = time.perf_counter()
            if options.inner == "newton":
                results = [search.plan(problem, options, bench["seed"])[0] for problem in problems]
                compile_time = 0.0
            else:
                results, report = search.plan_tasks(problems, options, bench["seed"])
                compile_time = report["compile_time_s"]
            elapsed = time.perf_counter() - started - compile_time
            certified = sum(best is not None for best in results)
            rows.append({"variant": variant, "batch": batch, "starts": options.starts, "compile_time_s": compile_time,
                         "time_s": elapsed, "certified": certified, "certified_per_s": certified / elapsed,
                         "solves_per_s": batch / elapsed, "load_average": os.getloadavg()[0]})
            print(f"throughput: {rows[-1]}", flush=True)
    return rows


def success_rate(bench: dict) -> dict:
    tasks = random_task_configs(bench["throughput_task"], bench["random_tasks"], bench["random_distance"],
                                bench["random_duration"], bench["seed"] + 2, ("translate", "periodic", "slope"),
                                bench["random_speed"], bench["random_slope_deg"])
    variant = bench["variants"][0]
    options = variant_options(tasks[0][0].solver.relaxed, variant, starts=bench["random_starts"])
    per_task, started = [], time.perf_counter()
    for cfg, problem in tasks:
        tic = time.perf_counter()
        best, report = search.plan(problem, options, bench["seed"])
        per_task.append({"kind": task_kind(cfg),
                         "distance": cfg.task.distance, "duration": cfg.task.duration, "speed": cfg.task.speed,
                         "slope_deg": cfg.terrain.angle_deg if cfg.terrain.kind == "slope" else 0.0,
                         "certified": best is not None, "objective": None if best is None else best.objective,
                         "time_s": time.perf_counter() - tic, "compile_time_s": report["compile_time_s"]})
        print(f"success {len(per_task)}/{len(tasks)}: {per_task[-1]}", flush=True)
    elapsed = time.perf_counter() - started
    out = {"variant": variant, "tasks": len(tasks), "starts": bench["random_starts"],
           "certified": sum(r["certified"] for r in per_task), "wall_time_s": elapsed,
           "compile_time_s": sum(r["compile_time_s"] for r in per_task), "per_task": per_task}
    out["success_rate"] = out["certified"] / out["tasks"]
    print(f"success: {out['certified']}/{out['tasks']} ({elapsed:.0f} s)", flush=True)
    return out


def task_kind(cfg) -> str:
    return "slope" if cfg.terrain.kind == "slope" else cfg.task.kind


def hamming(a: str | None, b: str | None) -> int | None:
    """Contact bits in which two schedule labels differ."""
    if a is None or b is None:
        return None
    return int(np.abs(program.parse_sequence(a) - program.parse_sequence(b)).sum())


def enumeration_costs(exact) -> dict[str, float]:
    """The enumeration's certified cost of every schedule it certified, by label."""
    return {r["sequence"]: r["cost"] for r in exact.details["table"] if r["verified"]}


TASK_KEYS = ("grid", "kind", "distance", "duration", "speed", "slope_deg")


def task_row(cfg) -> dict:
    """A random task's :data:`TASK_KEYS`: what names it in a quality run."""
    return {"grid": f"{cfg.grid.phases}x{cfg.grid.knots_per_phase}", "kind": task_kind(cfg),
            "distance": cfg.task.distance, "duration": cfg.task.duration, "speed": cfg.task.speed,
            "slope_deg": cfg.terrain.angle_deg if cfg.terrain.kind == "slope" else 0.0}


def reference_rows(paths: list[str]) -> dict[tuple, dict]:
    """Finished quality runs' enumeration results by task (``quality_reference``): the enumeration's best does not
    depend on the relaxed planner, so a rerun after a change to the planner may reuse them."""
    import json

    rows = [r for path in paths for r in json.loads(Path(path).read_text())["per_task"]]
    return {tuple(r[k] for k in TASK_KEYS): r for r in rows}


def search_diagnosis(row: dict, report: dict) -> dict:
    """How the search met the enumeration's best schedule: never solved, or solved with which verdict and cost,
    and the cheapest certified one-flip neighbour of the returned schedule the enumeration knows."""
    best, mine, costs = row["enumeration_schedule"], row["relaxed_schedule"], row["enumeration_costs"]
    tried = [r for r in report.get("schedules", []) if r["schedule"] == best]
    neighbours = {s: c for s, c in costs.items() if mine is not None and hamming(s, mine) == 1}
    cheapest = min(neighbours, key=neighbours.get, default=None)
    return {"best_tried": bool(tried),
            "best_as_solved": None if not tried else {k: tried[0][k] for k in ("status", "objective", "verified",
                                                                             "iterations", "move")},
            "cheapest_neighbour": cheapest,
            "cheapest_neighbour_ratio": None if cheapest is None or row["relaxed_cost"] is None
            else neighbours[cheapest] / row["relaxed_cost"]}


def restart_account(report: dict, exact_cost: float | None) -> dict:
    """What the search's restarts added: the cheapest certified cost of the search before them (restart 0, the
    same solves as with ``search_restarts = 0``) and its ratio to the enumeration's best, the solves of the
    restarts, the descent that certified the returned schedule, and the search's interior-point iterations."""
    rows = report.get("schedules", [])
    main = [r["objective"] for r in rows if r.get("restart", 0) == 0 and r["verified"]]
    returned = [r.get("restart", 0) for r in rows if r["schedule"] == report.get("best_schedule")]
    main_cost = min(main, default=None)
    return {"main_search_cost": main_cost,
            "ratio_without_restarts": None if main_cost is None or exact_cost is None else main_cost / exact_cost,
            "restart_solves": sum(r.get("restart", 0) > 0 for r in rows),
            "returned_by_restart": returned[0] if returned else None,
            "search_iterations": search_iterations(report)["iterations"]}


def quality(bench: dict, run_dir: Path) -> dict:
    """The relaxed planner against the JAX enumeration's best schedule on seeded random tasks (part 4); the result
    so far is written to ``quality.json`` after every task."""
    variant, rows, grids = bench["variants"][0], [], []
    reference = reference_rows(bench["quality_reference"])
    result = {"variant": variant, "starts": bench["quality_starts"], "reference": bench["quality_reference"],
              "grids": grids, "per_task": rows}
    for grid in bench["quality_grids"]:
        phases = grid[0]
        tasks = list(enumerate(quality_tasks(bench, grid)))[bench["quality_skip"]:]
        for index, (cfg, problem) in sorted(tasks, key=lambda task: task[0] not in bench["quality_first"]):
            options = variant_options(cfg.solver.relaxed, variant, starts=bench["quality_starts"])
            load = os.getloadavg()[0]
            started = time.perf_counter()
            with jax.enable_x64(True):
                best, report = search.plan(problem, options, bench["seed"])
            relaxed_time = time.perf_counter() - started
            row = task_row(cfg) | {"task": index}
            known = reference.get(tuple(row[k] for k in TASK_KEYS))
            if known is None:
                exact_options = dataclasses.replace(
                    cfg.solver, name="enumerate", time_limit=bench["quality_time_limit"],
                    enumerate=dataclasses.replace(cfg.solver.enumerate, backend="jax", max_sequences=4 ** phases))
                started = time.perf_counter()
                exact = enumerate_solver.solve(problem, exact_options, None, DEFAULT_TOL)
                known = {"enumeration_cost": exact.objective, "enumeration_schedule": exact.details.get("best_sequence"),
                         "enumeration_time_s": time.perf_counter() - started,
                         "enumeration_compile_s": exact.compile_time_s or 0.0,
                         "enumeration_status": exact.status.value, "sequences": exact.details["n_sequences"],
                         "enumeration_costs": enumeration_costs(exact), "enumeration_load_average": load}
            relaxed_cost = None if best is None else best.objective
            exact_cost = known["enumeration_cost"]
            row |= {"relaxed_cost": relaxed_cost, "enumeration_cost": exact_cost,
                    "ratio": None if relaxed_cost is None or exact_cost is None else relaxed_cost / exact_cost,
                    "relaxed_schedule": report.get("best_schedule"),
                    "one_flip_optimal": report.get("one_flip_optimal"), "solves": len(report.get("schedules", [])),
                    "homotopy_iterations": int(np.sum(report.get("homotopy_iterations", 0))),
                    "certified_solves": report.get("certified"),
                    "relaxed_time_s": relaxed_time, "relaxed_compile_s": report["compile_time_s"],
                    "relaxed_solving_s": report.get("batch_time_s"),
                    "load_average": load,
                    **{k: known[k] for k in ("enumeration_schedule", "enumeration_time_s", "enumeration_compile_s",
                                             "enumeration_status", "sequences", "enumeration_costs",
                                             "enumeration_load_average")}}
            row["flips_apart"] = hamming(row["relaxed_schedule"], row["enumeration_schedule"])
            row |= search_diagnosis(row, report) | restart_account(report, exact_cost)
            rows.append(row)
            print(f"quality {len(rows)}: " + str({k: v for k, v in row.items() if k != "enumeration_costs"}),
                  flush=True)
            grids[:] = quality_summary(rows)
            write_json(run_dir / "quality.json", result)
    return result


def quality_tasks(bench: dict, grid: list) -> list:
    """The seeded random tasks of one entry of ``quality_grids`` (translate, periodic and slope in turn)."""
    phases, knots, count = (*grid, bench["quality_tasks"])[:3]
    return random_task_configs(bench["throughput_task"], count, bench["random_distance"], bench["random_duration"],
                               bench["seed"] + 3, ("translate", "periodic", "slope"), bench["random_speed"],
                               bench["random_slope_deg"], grid=(phases, knots), extra=tuple(bench["quality_sets"]))


def search_iterations(report: dict) -> dict:
    """The schedule search's solves and interior-point iterations, in all and by how each solve ended."""
    rows = report.get("schedules", [])
    statuses = sorted({r["status"] for r in rows})
    return {"solves": len(rows), "iterations": sum(r["iterations"] for r in rows),
            "by_status": {s: {"solves": sum(r["status"] == s for r in rows),
                              "iterations": sum(r["iterations"] for r in rows if r["status"] == s)}
                          for s in statuses}}


def enumeration_with_window(problem: Problem, window: int) -> dict:
    """Every schedule's fixed-contact NLP as the JAX enumeration solves it, with the stall window ``window``:
    the certified cost by label, the iterations and how each solve ended."""
    from cheetah_jax.optim.solution import OptimStatus
    from cheetah_jax.relaxed.second_order import fixed_contact as fc
    from cheetah_jax.verify import verify_variables

    schedules = enumerate_solver.all_schedules(problem.n_phases)
    fcp = fc.fixed_contact_program(problem)
    run = fc.solve_until(fcp, problem, schedules, np.inf, chunk=1,  # the search's compiled program
                         options=fc.FIXED_CONTACT_OPTIONS._replace(stall_window=window))
    costs, iterations, statuses = {}, 0, {}
    for index, result, i in run.rows():
        status = OptimStatus(int(result.status[i]))
        iterations += int(result.iterations[i])
        statuses[status.name.lower()] = statuses.get(status.name.lower(), 0) + 1
        if status is OptimStatus.CONVERGED and verify_variables(problem, result.variables[i], DEFAULT_TOL).ok:
            costs[program.footholds.label(problem, schedules[index])] = float(result.cost[i])
    return {"costs": costs, "iterations": iterations, "statuses": statuses}


def early_stop(bench: dict) -> dict:
    """Part 5: the stall windows on the planner's search and on the enumeration's solves (module docstring)."""
    cfg = resolve_plan_config(load_plan_config(bench["throughput_task"], [f"solver.seed={bench['seed']}"]))
    problem = Problem.from_config(cfg)
    planner_rows = []
    for window in bench["early_stop_windows"]:
        options = variant_options(cfg.solver.relaxed, bench["variants"][0], search_stall_window=window)
        with jax.enable_x64(True):
            best, report = search.plan(problem, options, bench["seed"])
        planner_rows.append({"window": window, "cost": None if best is None else best.objective,
                             "schedule": report.get("best_schedule"), **search_iterations(report)})
        print(f"early stop, {Path(bench['throughput_task']).stem}: {planner_rows[-1]}", flush=True)
    enumeration_rows = []
    for cfg, problem in quality_tasks(bench, bench["quality_grids"][0])[:bench["early_stop_tasks"]]:
        known = None
        for window in bench["early_stop_windows"]:
            with jax.enable_x64(True):
                found = enumeration_with_window(problem, window)
            costs = found["costs"]
            known = costs if known is None else known  # the first window's: the baseline
            enumeration_rows.append({
                **task_row(cfg), "window": window, **found, "certified": len(costs),
                "lost": sorted(set(known) - set(costs)), "gained": sorted(set(costs) - set(known)),
                "largest_cost_change": max((abs(costs[k] - known[k]) for k in set(costs) & set(known)), default=0.0),
                "best_cost": min(costs.values(), default=None)})
            print(f"early stop, enumeration: { {k: v for k, v in enumeration_rows[-1].items() if k != 'costs'} }",
                  flush=True)
    return {"planner": planner_rows, "enumeration": enumeration_rows}


def quality_summary(rows: list[dict]) -> list[dict]:
    """Per grid: tasks, certified, within 1 % and above 5 % of the enumeration's best, the worst ratio."""
    out = []
    for grid in dict.fromkeys(r["grid"] for r in rows):
        mine = [r for r in rows if r["grid"] == grid]
        ratios = [r["ratio"] for r in mine if r["ratio"] is not None]
        out.append({"grid": grid, "tasks": len(mine), "certified": sum(r["relaxed_cost"] is not None for r in mine),
                    "compared": len(ratios), "within_1pct": sum(q <= 1.01 for q in ratios),
                    "above_5pct": sum(q > 1.05 for q in ratios), "worst_ratio": max(ratios, default=None),
                    "within_1pct_without_restarts": sum(r.get("ratio_without_restarts") is not None
                                                        and r["ratio_without_restarts"] <= 1.01 for r in mine),
                    "mean_solves": sum(r["solves"] for r in mine) / len(mine),
                    "one_flip_optimal": sum(bool(r["one_flip_optimal"]) for r in mine)})
    return out


def fmt(value, spec=".4g"):
    return "-" if value is None else (format(value, spec) if isinstance(value, float) else str(value))


def quality_markdown(result: dict) -> list[str]:
    lines = ["", f"## Quality against the JAX enumeration ({result['variant']}, {result['starts']} starts)", "",
             "| grid | tasks | certified | within 1 % | above 5 % | worst ratio | one-flip optimal |",
             "|---|---|---|---|---|---|---|"]
    for g in result["grids"]:
        lines.append(f"| {g['grid']} | {g['tasks']} | {g['certified']} | {g['within_1pct']}/{g['compared']} | "
                     f"{g['above_5pct']} | "
                     f"{fmt(g['worst_ratio'], '.4f')} | {g['one_flip_optimal']} |")
    lines += ["", "| grid | kind | ratio | relaxed | best | flips apart | solves | relaxed (s) | compile (s) | "
              "solving (s) | enumeration (s) | compile (s) | enumeration / solving | load |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in result["per_task"]:
        solving = r.get("relaxed_solving_s")  # rows of runs before it was recorded have none
        speedup = None if not solving else r["enumeration_time_s"] / solving
        lines.append(f"| {r['grid']} | {r['kind']} | {fmt(r['ratio'], '.4f')} | {fmt(r['relaxed_schedule'])} | "
                     f"{fmt(r['enumeration_schedule'])} | {fmt(r['flips_apart'])} | {r['solves']} | "
                     f"{r['relaxed_time_s']:.1f} | {r['relaxed_compile_s']:.1f} | {fmt(solving, '.2f')} | "
                     f"{r['enumeration_time_s']:.1f} | {r['enumeration_compile_s']:.1f} | {fmt(speedup, '.1f')} | "
                     f"{r['load_average']:.1f} |")
    return lines


def markdown(standard, rates, success, quality_result=None) -> str:
    lines = ["## Standard tasks", "",
             "| task | solver | status | cost | gap to best exact | compile (s) | time to certified (s) | certified starts |",
             "|---|---|---|---|---|---|---|---|"] if standard is not None else []
    for r in standard or []:
        lines.append(f"| {r['task']} | {r['solver']} | {r['status']} | {fmt(r['objective'], '.5f')} | "
                     f"{fmt(r.get('gap_to_best_exact'), '.2%')} | {fmt(r['compile_time_s'], '.1f')} | "
                     f"{fmt(r['time_to_certified_s'], '.2f')} | {fmt(r.get('certified_starts'))} |")
    if rates is not None:
        lines += ["", "## Throughput (random translate tasks after compile)", "",
                  "| variant | batch | starts | compile (s) | time (s) | certified | certified plans/s | tasks/s | load |",
                  "|---|---|---|---|---|---|---|---|---|"]
    for r in rates or []:
        lines.append(f"| {r['variant']} | {r['batch']} | {r['starts']} | {r['compile_time_s']:.1f} | {r['time_s']:.2f} | "
                     f"{r['certified']} | {r['certified_per_s']:.2f} | {r['solves_per_s']:.2f} | {r['load_average']:.1f} |")
    if quality_result is not None:
        lines += quality_markdown(quality_result)
    if success is None:
        return "\n".join(lines) + "\n"
    kinds = sorted({r["kind"] for r in success["per_task"]})
    by_kind = ", ".join(f"{k} {sum(r['certified'] for r in success['per_task'] if r['kind'] == k)}/"
                        f"{sum(r['kind'] == k for r in success['per_task'])}" for k in kinds)
    lines += ["", f"## Success rate ({success['variant']}): {success['certified']}/{success['tasks']} random tasks "
              f"certified ({success['success_rate']:.0%}; {by_kind}), {success['starts']} starts each, "
              f"{success['wall_time_s']:.0f} s in all ({success['compile_time_s']:.0f} s compiling)", ""]
    return "\n".join(lines)


def plot_success(run_dir: Path) -> Path:
    """Random tasks per kind against their main parameter: certified ones by cost, failures as red crosses."""
    import json

    import matplotlib.pyplot as plt

    from cheetah_jax.plots import save_figure

    rows = json.loads((run_dir / "success.json").read_text())["per_task"]
    parameter = {"translate": ("mean speed (m/s)", lambda r: r["distance"] / r["duration"]),
                 "periodic": ("speed (m/s)", lambda r: r["speed"]),
                 "slope": ("slope (deg)", lambda r: r["slope_deg"])}
    kinds = [k for k in parameter if any(r["kind"] == k for r in rows)]
    fig, axes = plt.subplots(1, len(kinds), figsize=(4.2 * len(kinds), 3.6), dpi=110, squeeze=False)
    for ax, kind in zip(axes[0], kinds):
        label, value = parameter[kind]
        mine = [r for r in rows if r["kind"] == kind]
        ok, failed = [r for r in mine if r["certified"]], [r for r in mine if not r["certified"]]
        ax.scatter([value(r) for r in ok], [r["objective"] for r in ok], s=28, label=f"certified ({len(ok)})")
        if failed:
            ax.scatter([value(r) for r in failed], [0.0] * len(failed), marker="x", c="red", s=40,
                       label=f"no certified plan ({len(failed)})")
        ax.set_xlabel(label)
        ax.set_ylabel("cost of the certified plan")
        ax.set_title(kind)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, run_dir / "success.png")


PARTS = {"standard": (standard_tasks, "standard.json"), "throughput": (throughput, "throughput.json"),
         "success": (success_rate, "success.json"), "quality": (quality, "quality.json"),
         "early_stop": (early_stop, "early_stop.json")}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", nargs="?", help="benchmark config (TOML)")
    parser.add_argument("--plot", type=Path, metavar="RUN_DIR", help="only plot a finished run")
    parser.add_argument("--parts", nargs="+", choices=PARTS, default=list(PARTS), help="the parts to run")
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
    run_dir = new_recorded_run(bench["out"], "relaxed", {"bench": bench, "config_file": args.config,
                                                         "parts": args.parts})
    results = {}
    for part, (run, file) in PARTS.items():
        if part in args.parts:
            results[part] = run(bench, run_dir) if part in ("standard", "quality") else run(bench)
            write_json(run_dir / file, results[part])
    atomic_write_text(run_dir / "table.md", markdown(results.get("standard"), results.get("throughput"),
                                                     results.get("success"), results.get("quality")))
    if "success" in results:
        plot_success(run_dir)
    print(f"wrote {run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
