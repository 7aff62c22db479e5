"""``cheetah-jax plan CONFIG [--solver NAME] [--set section.key=value ...] [--out DIR] [--start PLAN]``.

Writes ``DIR/plan.json`` (the plan with its resolved config) and ``DIR/provenance.json`` (versions, git revision),
and prints where the command's seconds went (:mod:`cheetah_jax.phases`: imports, problem build, tracing and
lowering, compile or cache load, iterations, search, verification, writing), as ``plan.json``'s ``solver.phases``
records them. Writing is the provenance and the plan's data; the final write of plan.json is not in it.
"""

from __future__ import annotations

import argparse
import json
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
    from cheetah_jax import phases

    with phases.phase("imports", "the plan command's modules"):
        from cheetah_jax.io import atomic_write_text, provenance, write_json
        from cheetah_jax.plan import load_plan
        from cheetah_jax.solvers.run import run_solver

    overrides = list(args.overrides) + ([f"solver.name='{args.solver}'"] if args.solver else [])
    cfg = load_plan_config(args.config, overrides)
    start = load_plan(args.start) if args.start else None
    out_dir = args.out or Path("results") / "plans" / Path(args.config).stem / cfg.solver.name
    print(f"planning {args.config} with {cfg.solver.name} (time limit {cfg.solver.time_limit:g} s) ...", flush=True)
    plan = run_solver(cfg, start=start, tol=args.tol)
    with phases.phase("writing", "provenance and the plan's data"):
        write_json(Path(out_dir) / "provenance.json", provenance())  # the resolved config is in plan.json
        data = plan.to_dict()
    data["solver"]["phases"] = phases.snapshot()  # the whole command, not only the solve
    plan.solver.details["phases"] = data["solver"]["phases"]
    path = atomic_write_text(Path(out_dir) / "plan.json", json.dumps(data, indent=1) + "\n")
    print(summarize(plan))
    print(f"wrote {path}")
    return 0 if plan.solver.verification.ok else 1


def summarize(plan) -> str:
    """What a user reads after a solve: status, cost, bound and gap, times and where they went, the verifier's
    verdict, contacts."""
    from cheetah_jax import phases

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
    if solver.details.get("first_certified_s") is not None:  # the relaxed planner's search
        lines.append(f"certified   first after {solver.details['first_certified_s']:.2f} s of solving, the plan "
                     f"returned after {solver.details['best_found_s']:.2f} s")
    if "nodes" in solver.details:  # SCIP's branch-and-bound
        rounding = solver.details.get("nlp_rounding")
        heuristic = "" if rounding is None else (f"; its NLP rounding solved {rounding['stone_choices_solved']} "
                                                 f"schedules and SCIP kept {rounding['plans_stored']} of their plans")
        lines.append(f"search      {solver.details['nodes']} nodes{heuristic}")
    if "phases" in solver.details:
        lines.append(f"time spent  {phases.summary(solver.details['phases']['totals_s'])}")
    if solver.message:
        lines.append(f"note        {solver.message}")
    if solver.error:
        lines.append(f"error       {solver.error}")
    return "\n".join(lines)
