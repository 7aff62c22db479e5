"""The larger fuzz run: many seeded hostile cases (tests/fuzzing.py), each in its own process with a timeout.

    python benchmarks/fuzz.py --plan-cases 120 --seed 0 --timeout 240 --out results/reliability

Every case must end with exit 2 and one ``error:`` line, or run and write a plan that claims feasibility only
if the verifier grants it; a traceback, a hang (killed at ``--timeout``) or an over-claiming plan is counted as a
misbehaviour. Writes ``OUT/fuzz.json`` (every case, its exit, its verdict) and ``OUT/fuzz.md`` (counts and the
misbehaving cases) atomically.
"""

from __future__ import annotations

import argparse
import collections
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import fuzzing  # noqa: E402

from cheetah_jax.io import atomic_write_text, provenance, write_json  # noqa: E402

SOLVERS = ["relaxed", "ipopt", "scip", "bonmin", "enumerate", "fixed_schedule"]


def run_case(case: fuzzing.Case, timeout: float) -> tuple[fuzzing.Outcome, float]:
    started = time.perf_counter()
    try:
        done = subprocess.run([sys.executable, "-m", "cheetah_jax.cli", *case.argv], capture_output=True, text=True,
                              timeout=timeout, env={**os.environ, "JAX_PLATFORMS": "cpu"})
        outcome = fuzzing.judge(case, done.returncode, done.stderr)
    except subprocess.TimeoutExpired:
        outcome = fuzzing.judge(case, None, "")
    return outcome, time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plan-cases", type=int, default=120)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=240.0, help="seconds per case before it counts as a hang")
    parser.add_argument("--out", type=Path, default=Path("results/reliability"))
    args = parser.parse_args()
    rng = random.Random(args.seed)
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        work = Path(scratch)
        cases = fuzzing.plan_cases(rng, args.plan_cases, work, SOLVERS) + fuzzing.file_cases(rng, work)
        for i, case in enumerate(cases):
            outcome, seconds = run_case(case, args.timeout)
            rows.append({"case": case.name, "argv": [a.replace(scratch, "$TMP") for a in case.argv],
                         "exit_code": outcome.exit_code, "ok": outcome.ok, "verdict": outcome.why.replace(scratch, "$TMP"),
                         "seconds": round(seconds, 2)})
            print(f"[{i + 1}/{len(cases)}] {'ok ' if outcome.ok else 'BAD'} {seconds:6.1f} s  {case.name}: "
                  f"{rows[-1]['verdict'][:100]}", flush=True)
    bad = [r for r in rows if not r["ok"]]
    by_verb = collections.Counter(r["case"].split("/")[0] for r in rows)
    summary = {"command": " ".join(["python", "benchmarks/fuzz.py", *sys.argv[1:]]), "seed": args.seed,
               "tried": len(rows), "misbehaved": len(bad), "by_verb": dict(by_verb),
               "rejected_with_one_line": sum(r["exit_code"] == 2 and r["ok"] for r in rows),
               "ran": sum(r["exit_code"] in (0, 1) for r in rows), "load_average": os.getloadavg(),
               "provenance": provenance(), "cases": rows}
    write_json(args.out / "fuzz.json", summary)
    lines = ["# Fuzzing the command line", "", f"Made by `{summary['command']}` (load average at the end "
             f"{summary['load_average'][0]:.2f}).", "",
             f"Tried {len(rows)} cases ({', '.join(f'{v} {k}' for k, v in sorted(by_verb.items()))}): "
             f"{summary['rejected_with_one_line']} rejected with one line and exit 2, {summary['ran']} ran to a "
             f"normal exit, **{len(bad)} misbehaved**.", ""]
    if bad:
        lines += ["| case | exit | what went wrong |", "|---|---|---|"]
        lines += [f"| `{r['case']}` | {r['exit_code']} | {r['verdict']} |" for r in bad]
    atomic_write_text(args.out / "fuzz.md", "\n".join(lines) + "\n")
    print(f"{len(rows)} cases, {len(bad)} misbehaved; wrote {args.out / 'fuzz.json'}")


if __name__ == "__main__":
    main()
