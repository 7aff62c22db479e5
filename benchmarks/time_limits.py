"""Does every solver stop within ``solver.time_limit`` + 10 % + 5 s, and say ``time_limit``?

    python benchmarks/time_limits.py --config configs/translate.toml --limits 10 30 --out results/reliability

Each solver plans a task it cannot finish within the limit (the standard 4-phase x 10-knot translate task: SCIP
cannot close its gap, the enumeration cannot solve 256 NLPs, Bonmin cannot finish its tree) through
``cheetah-jax plan`` in its own process, one solver at a time. Per run it records the solver's wall time as the
plan file states it (``solve_time_s``: the whole solve, model building and child processes included), the
process's wall time (Python and library imports included), the status and message, and whether the solver's time
is within ``limit * 1.1 + 5``. A process still running at ``--kill-after`` x limit + 120 s is killed and recorded
as an overrun. The machine may be shared: the load average (``uptime``) before and after each run is recorded.
Writes ``OUT/time_limits.json`` and the table section of ``OUT/README.md`` atomically.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from cheetah_jax.io import atomic_write_text, provenance, write_json

SOLVERS = ["relaxed", "ipopt", "scip", "bonmin", "enumerate", "fixed_schedule"]
#: Per-solver settings of this benchmark: one process at a time on a shared machine, a schedule for fixed_schedule.
SOLVER_SETTINGS = {"enumerate": ["solver.enumerate.workers=1"],
                   "fixed_schedule": ["solver.fixed_schedule.schedule='D.DD'"]}
BEGIN, END = "<!-- time_limits: begin -->", "<!-- time_limits: end -->"


def allowed(limit: float) -> float:
    """The promise every solver keeps: ``solver.time_limit`` + 10 % + 5 s."""
    return 1.1 * limit + 5.0


def load_average() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip().split("load average:")[-1].strip()


def run_one(config: str, solver: str, limit: float, kill_after: float) -> dict:
    overrides = [f"solver.time_limit={limit}", *SOLVER_SETTINGS.get(solver, [])]
    with tempfile.TemporaryDirectory() as out:
        argv = [sys.executable, "-m", "cheetah_jax.cli", "plan", config, "--solver", solver, "--out", out,
                *(arg for item in overrides for arg in ("--set", item))]
        load_before = load_average()
        started = time.perf_counter()
        try:
            done = subprocess.run(argv, capture_output=True, text=True, timeout=kill_after * limit + 120,
                                  env={**os.environ, "JAX_PLATFORMS": "cpu"})
            returncode, stderr = done.returncode, done.stderr
        except subprocess.TimeoutExpired:
            returncode, stderr = None, "killed by the benchmark"
        process_wall = time.perf_counter() - started
        plan_file = Path(out) / "plan.json"
        plan = json.loads(plan_file.read_text()) if plan_file.is_file() else None
    report = (plan or {}).get("solver", {})
    solve_time = report.get("solve_time_s")
    return {
        "solver": solver, "limit_s": limit, "allowed_s": allowed(limit), "overrides": overrides,
        "solve_time_s": solve_time, "process_wall_s": process_wall, "exit_code": returncode,
        "status": None if plan is None else plan["status"], "message": report.get("message"),
        "within": solve_time is not None and solve_time <= allowed(limit),
        "load_before": load_before, "load_after": load_average(),
        "stderr_tail": None if plan is not None else stderr[-2000:],
    }


def _fmt(value, spec: str = ".1f") -> str:
    return "-" if value is None else format(value, spec)


def markdown(rows: list[dict], command: str, config: str) -> str:
    lines = [BEGIN, "## Time limits", "",
             f"`{command}` (task: `{config}`; each solver in its own process, one at a time, on a shared 2-core "
             "machine). `solver time` is the plan file's `solve_time_s` (the whole solve, model building and child "
             "processes included) and is what `within` judges against limit x 1.1 + 5 s; `process` adds Python's "
             "and the libraries' imports. Load: the 1/5/15-minute load average before the run.", "",
             "| solver | limit (s) | allowed (s) | solver time (s) | process (s) | status | within | load | message |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        message = (r["message"] or "").replace("|", "/")[:120]
        lines.append(f"| {r['solver']} | {r['limit_s']:g} | {r['allowed_s']:g} | {_fmt(r['solve_time_s'])} | "
                     f"{_fmt(r['process_wall_s'])} | {r['status'] or 'no plan file'} | "
                     f"{'yes' if r['within'] else '**no**'} | {r['load_before']} | {message} |")
    return "\n".join(lines + [END]) + "\n"


def write_section(readme: Path, section: str) -> None:
    """Put ``section`` into ``readme`` in place of an earlier one (other sections are kept)."""
    text = readme.read_text() if readme.is_file() else "# Reliability\n\n"
    if BEGIN in text and END in text:
        text = text[:text.index(BEGIN)] + section + text[text.index(END) + len(END) + 1:]
    else:
        text = text.rstrip("\n") + "\n\n" + section
    atomic_write_text(readme, text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="configs/translate.toml")
    parser.add_argument("--limits", type=float, nargs="+", default=[10.0, 30.0])
    parser.add_argument("--solvers", nargs="+", default=SOLVERS, choices=SOLVERS)
    parser.add_argument("--kill-after", type=float, default=10.0, help="kill a run at this many limits + 120 s")
    parser.add_argument("--out", type=Path, default=Path("results/reliability"))
    args = parser.parse_args()
    command = "python " + " ".join(sys.argv)
    rows = []
    for limit in args.limits:
        for solver in args.solvers:
            rows.append(run_one(args.config, solver, limit, args.kill_after))
            r = rows[-1]
            print(f"{solver:15s} limit {limit:5g} s: solver {_fmt(r['solve_time_s'])} s, process "
                  f"{r['process_wall_s']:.1f} s, {r['status']}, within: {r['within']} (load {r['load_before']})",
                  flush=True)
    write_json(args.out / "time_limits.json", {"command": command, "config": args.config, "rows": rows,
                                               "provenance": provenance()})
    write_section(args.out / "README.md", markdown(rows, command, args.config))


if __name__ == "__main__":
    main()
