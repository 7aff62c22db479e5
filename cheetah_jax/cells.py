"""The cell of a solver comparison: solve one plan config, save the certified plan, its figures and metrics."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cheetah_jax.runner import Cell


def solve_plan_cell(run_dir: Path, cell: Cell) -> dict[str, Any]:
    """``cell.payload``: {"task", "solver", "config" (plan config dict), "start_from" (cell key or None),
    "figures" (bool)}. Writes ``plans/<key>.json`` (+ ``.png``, ``.gif``) and returns the cell's metrics."""
    from cheetah_jax.compare import contact_schedule
    from cheetah_jax.config import plan_config_from_dict
    from cheetah_jax.plan import load_plan, save_plan
    from cheetah_jax.program import Layout, row_count
    from cheetah_jax.solvers.run import run_solver

    payload = cell.payload
    cfg = plan_config_from_dict(payload["config"])
    start = None
    if payload.get("start_from"):
        start_path = run_dir / "plans" / f"{payload['start_from']}.json"
        start = load_plan(start_path) if start_path.is_file() else None
    plan = run_solver(cfg, start=start)
    plan_path = save_plan(run_dir / "plans" / f"{cell.key}.json", plan)
    if payload.get("figures", True) and plan.variables is not None:
        from cheetah_jax.plots import animate_plan, plot_plan

        title = f"{payload['task']} / {payload['solver']}: {plan.status}"
        plot_plan(plan, plan_path.with_suffix(".png"), title=title)
        animate_plan(plan, plan_path.with_suffix(".gif"), repeats=2 if cfg.task.kind == "periodic" else 1)
    report = plan.solver
    problem = plan.problem()
    return {
        "task": payload["task"],
        "solver": payload["solver"],
        "solver_name": cfg.solver.name,
        "program": {"variables": Layout(problem).size, "rows": row_count(problem)},  # its size, as solvers see it
        "status": plan.status,
        "objective": plan.objective,
        "max_violation": report.verification.max_violation,
        "verified": report.verification.ok,
        "failed_groups": list(report.verification.failed_groups),
        "solve_time_s": report.solve_time_s,
        "compile_time_s": report.compile_time_s,
        "gap": report.gap,
        "dual_bound": report.dual_bound,
        "history": [sample.to_dict() for sample in report.history] or None,
        "guarantee": report.guarantee or None,
        "start": None if report.start is None else report.start.to_dict(),
        "contact_schedule": contact_schedule(plan),
        "error": report.error,
        "plan": str(plan_path.relative_to(run_dir)),
    }
