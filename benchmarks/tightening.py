"""SCIP's gap after a fixed time on the standard tasks, before and after each tightening (issue 3, item 4).

The variants are cumulative: ``none`` (the program with its uniform physical bounds), then each switch of
:data:`cheetah_jax.solvers.tightening.LADDER` taken in turn. Every variant of a task gets the same start plan
(Bonmin's plan or the best enumerated one, as ``start`` says), so the primal side is shared and the gap
``(primal - dual) / dual`` mostly measures the dual bound, i.e. the tightness of the formulation. The long time
limit runs only for ``long_variants`` on ``long_tasks`` (CPU time on a shared 2-core machine).

    python benchmarks/tightening.py configs/bench_tightening.toml

writes ``results/tightening/<run id>/``: ``table.md``, ``table.json``, every plan, the start plans, a plot of
the dual bound over time, the resolved benchmark config and provenance.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from cheetah_jax.config import ConfigError, load_flat_config, load_plan_config
from cheetah_jax.io import atomic_write_text, new_run_dir, provenance, write_json
from cheetah_jax.plan import load_plan, save_plan
from cheetah_jax.solvers import tightening
from cheetah_jax.solvers.run import run_solver

KEYS = {"tasks": list, "time_limit": float, "long_time_limit": float, "long_tasks": list, "long_variants": list,
        "start": str,
        "start_time_limit": float, "seed": int, "out": str}


def variants() -> dict[str, dict]:
    """``none``, then the steps of :data:`tightening.LADDER` taken one after another."""
    out = {"none": dict(tightening.UNTIGHTENED)}
    current = dict(tightening.UNTIGHTENED)
    for name, value in tightening.LADDER:
        current[name] = value
        out[f"+{name}" if value is True else f"+{name}={value}"] = dict(current)
    return out


def load_bench_config(path: str) -> dict:
    data = load_flat_config(path, KEYS)
    if data["start"] not in ("bonmin", "enumerate", "none"):
        raise ConfigError(f"{path}: start = '{data['start']}' must be 'bonmin', 'enumerate' or 'none'")
    for variant in data["long_variants"]:
        if variant not in variants():
            raise ConfigError(f"{path}: long_variants has '{variant}', not one of {list(variants())}")
    for task in data["tasks"] + data["long_tasks"]:
        if not Path(task).is_file():
            raise ConfigError(f"{path}: task config '{task}' does not exist")
    return data


def row_of(task: str, variant: str, time_limit: float, plan) -> dict:
    report = plan.solver
    incumbents = [h.time_s for h in report.history if h.event == "incumbent"]
    return {"task": Path(task).stem, "variant": variant, "time_limit_s": time_limit, "status": plan.status,
            "primal": report.details.get("primal_bound"), "dual": report.dual_bound, "gap": report.gap,
            "nodes": report.details.get("nodes"), "first_incumbent_s": incumbents[0] if incumbents else None,
            "start_accepted": None if report.start is None else report.start.accepted,
            "verified": report.verification.ok}


def percent(value) -> str:
    return "-" if value is None else f"{100 * value:.2f} %"


def number(value) -> str:
    return "-" if value is None else f"{value:.5f}"


def markdown(rows: list[dict], bench: dict) -> str:
    lines = [f"# SCIP gap after {bench['time_limit']:g} s (and {bench['long_time_limit']:g} s for "
             f"{', '.join(bench['long_variants'])} on {', '.join(bench['long_tasks'])}), cumulative tightenings", "",
             "gap = (primal - dual) / dual (SCIP's definition); with objective_bound on, dual = max(SCIP's dual "
             "bound, the impulse bound). Every variant of a task starts from the same plan "
             f"(start = {bench['start']}). Measured on a shared 2-core machine (other jobs running). Command: "
             f"`python benchmarks/tightening.py {bench['config_file']}`.", "",
             f"| task | variant | dual @{bench['time_limit']:g}s | primal @{bench['time_limit']:g}s | "
             f"gap @{bench['time_limit']:g}s | gap @{bench['long_time_limit']:g}s | nodes | status |",
             "|---|---|---|---|---|---|---|---|"]
    long = {(r["task"], r["variant"]): r for r in rows if r["time_limit_s"] == bench["long_time_limit"]}
    for r in rows:
        if r["time_limit_s"] != bench["time_limit"]:
            continue
        other = long.get((r["task"], r["variant"]))
        lines.append(f"| {r['task']} | {r['variant']} | {number(r['dual'])} | {number(r['primal'])} | "
                     f"{percent(r['gap'])} | {percent(other['gap']) if other else 'not run'} | {r['nodes']} | "
                     f"{r['status']} |")
    return "\n".join(lines) + "\n"


def plan_file(task_stem: str, variant: str, limit: float) -> str:
    return f"plan-{task_stem}-{variant.strip('+').replace('=', '-')}-{limit:g}s.json"


def plot(plans: dict, path: Path) -> None:
    import matplotlib.pyplot as plt

    from cheetah_jax.plots import save_figure

    tasks = sorted({task for task, _, _ in plans})
    fig, axes = plt.subplots(1, len(tasks), figsize=(5.5 * len(tasks), 4.2), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for (t, variant, limit), plan in sorted(plans.items()):
            history = [h for h in plan.solver.history if h.dual is not None]
            if t != task or not history:
                continue
            style = "-" if limit == min(lim for tt, _, lim in plans if tt == t) else ":"
            ax.step([h.time_s for h in history], [h.dual for h in history], style, where="post",
                    marker=".", markersize=3, label=f"{variant} ({limit:g} s)")
        primal = [p.solver.details.get("primal_bound") for (t, _, _), p in plans.items() if t == task]
        primal = [p for p in primal if p is not None]
        if primal:
            ax.axhline(min(primal), color="k", lw=0.8, ls="--", label="best primal")
        ax.set(title=task, xlabel="SCIP time (s)", ylabel="dual bound", xscale="symlog")
        ax.set_xlim(left=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", nargs="?", help="benchmark config, e.g. configs/bench_tightening.toml")
    parser.add_argument("--replot", metavar="RUN_DIR", help="only redraw table.md and the plot of a finished run")
    args = parser.parse_args(argv)
    if args.replot:
        return replot(Path(args.replot))
    if args.config is None:
        parser.error("give a benchmark config, or --replot RUN_DIR")
    try:
        bench = load_bench_config(args.config)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    bench["config_file"] = args.config
    run_dir = new_run_dir(bench["out"], "tightening")
    write_json(run_dir / "bench_config.json", {**bench, "variants": variants()})
    write_json(run_dir / "provenance.json", provenance())
    rows, plans = [], {}
    jobs = [(task, name, bench["time_limit"]) for task in bench["tasks"] for name in variants()]
    jobs += [(task, name, bench["long_time_limit"]) for task in bench["long_tasks"] for name in bench["long_variants"]]
    starts = {}
    for task in dict.fromkeys(task for task, _, _ in jobs):
        if bench["start"] != "none":
            start_cfg = load_plan_config(task, [f'solver.name="{bench["start"]}"',
                                                f"solver.time_limit={bench['start_time_limit']}"])
            starts[task] = run_solver(start_cfg)
            save_plan(run_dir / f"start-{Path(task).stem}.json", starts[task])
            print(f"[start] {task}: {starts[task].status} cost {starts[task].objective}", flush=True)
    for i, (task, name, limit) in enumerate(jobs):
        cfg = load_plan_config(task, ['solver.name="scip"', f"solver.time_limit={limit}",
                                      f"solver.seed={bench['seed']}"])
        cfg = dataclasses.replace(cfg, solver=dataclasses.replace(
            cfg.solver, scip=dataclasses.replace(cfg.solver.scip, **variants()[name])))
        start = starts.get(task)
        tic = time.perf_counter()
        plan = run_solver(cfg, start=start if start is not None and start.variables is not None else None)
        plans[(Path(task).stem, name, limit)] = plan
        save_plan(run_dir / plan_file(Path(task).stem, name, limit), plan)
        rows.append(row_of(task, name, limit, plan))
        print(f"[{i + 1}/{len(jobs)}] {task} {name} {limit:g}s: {plan.status} gap {percent(rows[-1]['gap'])} "
              f"dual {number(rows[-1]['dual'])} ({time.perf_counter() - tic:.0f} s)", flush=True)
        write_json(run_dir / "table.json", rows)
        atomic_write_text(run_dir / "table.md", markdown(rows, bench))
    plot(plans, run_dir / "dual_bound.png")
    print(f"wrote {run_dir}")
    return 0


def replot(run_dir: Path) -> int:
    bench = json.loads((run_dir / "bench_config.json").read_text())
    rows = json.loads((run_dir / "table.json").read_text())
    plans = {(r["task"], r["variant"], r["time_limit_s"]): load_plan(run_dir / plan_file(r["task"], r["variant"],
                                                                                         r["time_limit_s"]))
             for r in rows}
    atomic_write_text(run_dir / "table.md", markdown(rows, bench))
    plot(plans, run_dir / "dual_bound.png")
    print(f"redrew {run_dir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
