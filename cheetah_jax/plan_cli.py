"""``cheetah-jax plan CONFIG [--solver NAME] [--set section.key=value ...] [--out DIR] [--start PLAN]``.

Writes ``DIR/plan.json`` (the plan with its resolved config) and ``DIR/provenance.json`` (versions, git revision).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from cheetah_jax.config import load_plan_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="plan config (TOML), e.g. configs/translate.toml")
    parser.add_argument("--solver", help="solver name (overrides solver.name)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override a config value, e.g. --set grid.phases=4 (repeatable)")
    parser.add_argument("--out", type=Path, help="output directory (default results/plans/<config>/<solver>)")
    parser.add_argument("--start", type=Path, help="a plan file to start the solver from")
    parser.add_argument("--tol", type=float, default=None, help="verifier tolerance (default 1e-5)")


def main(args: argparse.Namespace) -> int:
    from cheetah_jax.io import provenance, write_json
    from cheetah_jax.plan import load_plan, save_plan
    from cheetah_jax.solvers import run_solver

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
    return 0 if plan.solver["verification"]["ok"] else 1


def summarize(plan) -> str:
    solver = plan.solver
    def fmt(value, spec):
        return "-" if value is None else format(value, spec)
    lines = [
        f"status      {plan.status}",
        f"objective   {fmt(plan.objective, '.6g')}",
        f"dual bound  {fmt(solver.get('dual_bound'), '.6g')}   gap {fmt(solver.get('gap'), '.3%')}",
        f"solve time  {solver['solve_time_s']:.2f} s",
        f"verified    {solver['verification']['ok']} (max violation {solver['verification']['max_violation']:.2e})",
    ]
    if plan.variables is not None:
        contact = plan.variables.contact
        lines.append("contacts    front " + "".join(str(int(round(c))) for c in contact[:, 0])
                     + "  hind " + "".join(str(int(round(c))) for c in contact[:, 1]))
    if "error" in solver:
        lines.append(f"error       {solver['error']}")
    return "\n".join(lines)
