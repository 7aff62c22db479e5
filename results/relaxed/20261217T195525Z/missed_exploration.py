"""The 5 missed tasks of results/relaxed/20261217T161441Z (indices 10, 16, 23, 24, 27) with restarts."""
import importlib.util, json, sys, dataclasses
import jax
jax.config.update("jax_enable_x64", True)
from cheetah_jax.compilation import enable_compilation_cache
enable_compilation_cache()
spec = importlib.util.spec_from_file_location("b", "benchmarks/relaxed.py"); b = importlib.util.module_from_spec(spec); spec.loader.exec_module(b)
bench = b.load_bench_config("configs/bench_quality.toml")
ref = json.load(open("results/relaxed/20261217T161441Z/quality.json"))["per_task"]
tasks = b.quality_tasks(bench, bench["quality_grids"][0])
indices = [int(a) for a in sys.argv[2].split(",")]
changes = json.loads(sys.argv[1])
for i in indices:
    cfg, problem = tasks[i]
    options = b.variant_options(cfg.solver.relaxed, "newton", starts=8, **changes)
    best, report = b.search.plan(problem, options, 0)
    r = ref[i]
    it = b.search_iterations(report)
    print(json.dumps({"task": i, "kind": r["kind"], "changes": changes, "ratio": best.objective / r["enumeration_cost"] if best else None,
           "old_ratio": r["ratio"], "schedule": report["best_schedule"], "best": r["enumeration_schedule"],
           "solves": it["solves"], "old_solves": r["solves"], "iterations": it["iterations"],
           "restart_solves": sum(row.get("restart", 0) > 0 for row in report["schedules"]),
           "best_found_in_restart": next((row["restart"] for row in report["schedules"] if row["schedule"] == report["best_schedule"]), None)}), flush=True)
