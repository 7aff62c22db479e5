"""Where a ``plan`` command's seconds go, for every solver, in a first and a second process (issue 23, item 2).

Each variant of ``solvers`` (a solver, and for enumeration and ``fixed_schedule`` its backend) runs as
``cheetah-jax plan CONFIG --solver NAME --set ...`` in a process of its own, twice, with a cache folder of this
run (``CHEETAH_JAX_CACHE``, a temporary folder removed at the end): the first process meets an empty compilation cache and no saved
programs, the second finds what the first left. Per process: its wall time, the phases its ``plan.json``
records (:mod:`cheetah_jax.phases`: imports, problem build, tracing and lowering, compile or cache load,
iterations, search, verification, writing, other), how each program was obtained (traced or loaded), the cost
and the verifier's verdict, and the load average before and after (a number from a busy machine says so).
With ``server = true`` two more processes follow, served by a planning server started on the same cache
(``cheetah-jax serve``, :mod:`cheetah_jax.cli.server`): process 3 is the server's first command of the variant (it
loads the saved programs, or for the relaxed planner runs its first solve in a child), process 4 finds them in the
server's memory. Their wall time is the client's whole command; the local processes run with
``CHEETAH_JAX_SERVER=off``.
Written to ``results/latency/<run id>/``: ``latency.json`` and ``table.md``.

    python benchmarks/latency.py configs/bench_latency.toml
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from cheetah_jax.cli.server import SERVER_VARIABLE, code_key, listening
from cheetah_jax.compilation import CACHE_VARIABLE
from cheetah_jax.config import ConfigError, load_flat_config
from cheetah_jax.io import atomic_write_text, new_recorded_run, write_json
from cheetah_jax.phases import PHASES

KEYS = {"config": str, "sets": list, "solvers": list, "schedule": str, "time_limit": float, "out": str,
        "server": bool}
SERVER_START_S = 120.0  # the longest wait for a planning server to listen (its imports), a bound for a hang only

#: A variant's name and the command-line arguments that choose it (``{schedule}`` from the config).
VARIANTS = {
    "relaxed": ["--solver", "relaxed"],
    "ipopt": ["--solver", "ipopt"],
    "scip": ["--solver", "scip"],
    "bonmin": ["--solver", "bonmin"],
    "enumerate_ipopt": ["--solver", "enumerate", "--set", "solver.enumerate.backend='ipopt'"],
    "enumerate_jax": ["--solver", "enumerate", "--set", "solver.enumerate.backend='jax'"],
    "fixed_schedule_ipopt": ["--solver", "fixed_schedule", "--set", "solver.fixed_schedule.schedule='{schedule}'",
                             "--set", "solver.fixed_schedule.backend='ipopt'"],
    "fixed_schedule_jax": ["--solver", "fixed_schedule", "--set", "solver.fixed_schedule.schedule='{schedule}'",
                           "--set", "solver.fixed_schedule.backend='jax'"],
}


def load_bench_config(path: str) -> dict:
    bench = load_flat_config(path, KEYS)
    unknown = sorted(set(bench["solvers"]) - set(VARIANTS))
    if unknown:
        raise ConfigError(f"{path}: solvers: '{unknown[0]}' is unknown; known: {sorted(VARIANTS)}")
    return bench


def command(bench: dict, variant: str, out_dir: Path) -> list[str]:
    sets = [a for s in bench["sets"] + [f"solver.time_limit={bench['time_limit']}"] for a in ("--set", s)]
    chosen = [a.format(schedule=bench["schedule"]) for a in VARIANTS[variant]]
    return [sys.executable, "-m", "cheetah_jax.cli", "plan", bench["config"], *chosen, *sets, "--out", str(out_dir)]


def one_process(bench: dict, variant: str, run_dir: Path, cache: str, process: int, served: bool = False) -> dict:
    """Run one ``plan`` process on the cache folder ``cache`` (``served``: a planning server there runs it);
    read what its plan file says about its time."""
    out_dir = run_dir / "plans" / f"{variant}_{process}"
    env = dict(os.environ, **{CACHE_VARIABLE: cache}, **({} if served else {SERVER_VARIABLE: "off"}))
    load_before = os.getloadavg()[0]
    started = time.perf_counter()
    done = subprocess.run(command(bench, variant, out_dir), env=env, capture_output=True, text=True)
    wall = time.perf_counter() - started
    row = {"variant": variant, "process": process, "served": served, "wall_s": wall, "exit_code": done.returncode,
           "load_before": load_before, "load_after": os.getloadavg()[0]}
    plan_file = out_dir / "plan.json"
    if not plan_file.is_file():
        return row | {"error": done.stderr.strip().splitlines()[-1:] or ["no plan written"]}
    plan = json.loads(plan_file.read_text())
    recorded = plan["solver"].get("phases", {"totals_s": {}, "events": []})
    programs = [e for e in recorded["events"] if e["event"] == "program"]
    return row | {"status": plan["status"], "objective": plan["objective"],
                  "verified": plan["solver"].get("verification", {}).get("ok"),
                  "phases_s": recorded["totals_s"], "accounted_s": sum(recorded["totals_s"].values()),
                  "programs": {source: sum(e["source"] == source for e in programs)
                               for source in ("traced", "loaded", "in process")}}


@contextlib.contextmanager
def planning_server(cache: str):
    """A ``cheetah-jax serve`` process on the cache folder ``cache`` while the block runs, stopped by Ctrl-C after."""
    env = dict(os.environ, **{CACHE_VARIABLE: cache})
    path = Path(cache) / "server" / f"{code_key()}.sock"
    process = subprocess.Popen([sys.executable, "-m", "cheetah_jax.cli", "serve", "--idle", "3600"], env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        started = time.monotonic()
        while not listening(path):
            if process.poll() is not None or time.monotonic() - started > SERVER_START_S:
                raise RuntimeError(f"the planning server did not listen at {path}")
            time.sleep(0.1)
        yield
    finally:
        process.send_signal(signal.SIGINT)
        process.wait(timeout=60)


def markdown(bench: dict, rows: list[dict]) -> str:
    shown = [p for p in PHASES if any(p in r.get("phases_s", {}) for r in rows)]
    lines = [f"Task: `{bench['config']}` with {', '.join(f'`{s}`' for s in bench['sets']) or 'no changes'}; "
             f"time limit {bench['time_limit']:g} s; a fresh cache folder, so process 1 meets an empty cache and "
             "process 2 what process 1 left" + ("; processes 3 and 4 are served by a planning server started on "
                                                  "that cache (`cheetah-jax serve`)" if bench["server"] else "")
             + ".", "",
             "| solver | process | wall (s) | " + " | ".join(shown) + " | traced / loaded | status | cost | load |",
             "|---|---|---|" + "---|" * len(shown) + "---|---|---|---|"]
    for r in rows:
        totals = r.get("phases_s", {})
        cells = " | ".join(f"{totals[p]:.2f}" if p in totals else "-" for p in shown)
        programs = r.get("programs", {})
        cost = "-" if r.get("objective") is None else f"{r['objective']:.6f}"
        process = f"{r['process']} (served)" if r.get("served") else str(r["process"])
        lines.append(f"| {r['variant']} | {process} | {r['wall_s']:.2f} | {cells} | "
                     f"{programs.get('traced', 0)} / {programs.get('loaded', 0)} | {r.get('status', r.get('error'))} | "
                     f"{cost} | {r['load_before']:.1f}-{r['load_after']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", help="benchmark config (TOML), e.g. configs/bench_latency.toml")
    args = parser.parse_args(argv)
    try:
        bench = load_bench_config(args.config)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    run_dir = new_recorded_run(bench["out"], "latency", {"bench": bench, "config_file": args.config})
    rows = []
    for variant in bench["solvers"]:
        with tempfile.TemporaryDirectory(prefix="cheetah_latency_cache_") as cache:
            for process in (1, 2):
                rows.append(one_process(bench, variant, run_dir, cache, process))
                print(f"latency: {rows[-1]}", flush=True)
                write_json(run_dir / "latency.json", rows)  # each process as it finishes
            if bench["server"]:
                with planning_server(cache):
                    for process in (3, 4):
                        rows.append(one_process(bench, variant, run_dir, cache, process, served=True))
                        print(f"latency: {rows[-1]}", flush=True)
                        write_json(run_dir / "latency.json", rows)
    atomic_write_text(run_dir / "table.md", markdown(bench, rows))
    print(f"wrote {run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
