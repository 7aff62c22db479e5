"""``cheetah-jax plan CONFIG [--solver NAME] [--set section.key=value ...] [--out DIR] [--start PLAN]``.

Writes ``DIR/plan.json`` (the plan with its resolved config) and ``DIR/provenance.json`` (versions, git revision).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cheetah_jax.cli.arguments import add_overrides
from cheetah_jax.config import load_plan_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="plan config (TOML), e.g. configs/translate.toml")
    parser.add_argument("--solver", help="solver name (overrides solver.name)")
    add_overrides(parser, "grid.phases=4")
    parser.add_argument("--out", type=Path, help="output directory (default results/plans/<config>/<solver>)")
    parser.add_argument("--start", type=Path, help="a plan file to start the solver from")
    parser.add_argument("--tol", type=float, default=None, help="verifier tolerance (default 1e-5)")


def main(args: argparse.Namespace) -> int:
    from cheetah_jax.io import provenance, write_json
    from cheetah_jax.plan import load_plan, save_plan
    from cheetah_jax.solvers.run import run_solver

    overrides = list(args.overrides) + ([f"solver.name='{args.solver}'"] if args.solver else [])
    cfg = load_plan_config(args.config, overrides)
    start = load_plan(args.start) if args.start else None
    out_dir = args.out or Path("results") / "plans" / Path(args.config).stem / cfg.solver.name
    print(f"planning {args.config} with {cfg.solver.name} (time limit {cfg.solver.time_limit:g} s) ...", flush=True)
    plan = run_solver(cfg, start=start, tol=args.tol)
    path = save_plan(Path(out_dir) / "plan.json", plan)
    write_json(Path(out_dir) / "provenance.json", provenance())  # the resolved config is in plan.json
    print(summarize(plan))
    print(f"wrote {path}")
    return 0 if plan.solver.verification.ok else 1


def summarize(plan) -> str:
    """What a user reads after a solve: status, cost, bound and gap, times, the verifier's verdict, contacts."""
    solver = plan.solver

    def fmt(value, spec):
        return "-" if value is None else format(value, spec)

    compile_time = f" ({solver.compile_time_s:.2f} s of it compiling)" if solver.compile_time_s else ""
    lines = [
        f"status      {plan.status}",
        f"objective   {fmt(plan.objective, '.6g')}",
        f"dual bound  {fmt(solver.dual_bound, '.6g')}   gap {fmt(solver.gap, '.3%')}",
        f"solve time  {solver.solve_time_s:.2f} s{compile_time}",
        f"verified    {solver.verification.ok} (max violation {solver.verification.max_violation:.2e})",
    ]
    if plan.variables is not None:
        contact = plan.variables.contact
        lines.append("contacts    front " + "".join(str(int(round(c))) for c in contact[:, 0])
                     + "  hind " + "".join(str(int(round(c))) for c in contact[:, 1]))
    if solver.message:
        lines.append(f"note        {solver.message}")
    if solver.error:
        lines.append(f"error       {solver.error}")
    return "\n".join(lines)
