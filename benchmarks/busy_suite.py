"""Does the test suite pass on a busy machine? Run it with CPU-bound processes beside it.

    python benchmarks/busy_suite.py --burners 2 --out results/reliability

No test's verdict may depend on how fast the machine is (issue #26): a solver in a test stops on iteration, node or
evaluation limits, and any time limit is one that only a hang reaches. This script is the proof: it starts
``--burners`` processes that each keep one core busy (a tight NumPy loop), runs the fast suite as the README's test
command does (``pytest -q -n 2 --dist loadgroup --no-loadscope-reorder``), and stops the burners, however the script
ends (they die with it: :mod:`cheetah_jax.lifetime`). It records the suite's closing line, exit code, wall time and
the load average before, during (the 1-minute average just before the suite ends) and after, in
``OUT/busy_suite.json`` (written atomically) with the package versions and revision.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import re
import subprocess
import sys
import time
from pathlib import Path

from cheetah_jax.io import provenance, write_json
from cheetah_jax.lifetime import end_with_parent

ROOT = Path(__file__).resolve().parents[1]


def burn(parent_pid: int) -> None:
    """Keep one core busy until killed (or until the parent dies)."""
    end_with_parent(parent_pid)
    import numpy as np

    a = np.random.default_rng(0).normal(size=(64, 64))
    while True:
        a = np.tanh(a @ a.T / 64.0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--burners", type=int, default=2, help="CPU-bound processes beside the suite (default 2)")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "reliability")
    parser.add_argument("pytest_args", nargs="*",
                        default=["-q", "-n", "2", "--dist", "loadgroup", "--no-loadscope-reorder"],
                        help="arguments for pytest (default: the README's, -q -n 2 --dist loadgroup "
                             "--no-loadscope-reorder)")
    args = parser.parse_args(argv)
    if args.burners < 0:
        parser.error("--burners must be >= 0")

    context = multiprocessing.get_context("spawn")
    load_before = os.getloadavg()
    burners = [context.Process(target=burn, args=(os.getpid(),), daemon=True) for _ in range(args.burners)]
    for process in burners:
        process.start()
    time.sleep(5.0)  # let the burners load the cores before the suite starts
    started = time.perf_counter()
    try:
        suite = subprocess.Popen([sys.executable, "-m", "pytest", *args.pytest_args], cwd=ROOT, text=True,
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        lines = []
        for line in suite.stdout:
            print(line, end="", flush=True)
            lines.append(line.rstrip("\n"))
        load_during = os.getloadavg()
        returncode = suite.wait()
    finally:
        for process in burners:
            process.kill()
            process.join()
    wall = time.perf_counter() - started
    closing = next((line for line in reversed(lines) if re.search(r"\d+ (passed|failed|error)", line)), "")
    result = {"burners": args.burners, "pytest_args": args.pytest_args, "exit_code": returncode,
              "closing_line": closing.strip("= "), "wall_time_s": round(wall, 1),
              "load_average_before": load_before, "load_average_during": load_during,
              "load_average_after": os.getloadavg(), "cpu_count": os.cpu_count(), "provenance": provenance()}
    path = write_json(args.out / "busy_suite.json", result)
    print(f"{closing.strip('= ')} with {args.burners} CPU-bound processes beside the suite, "
          f"{wall / 60:.1f} min (load {load_during[0]:.1f}); wrote {path}")
    return returncode


if __name__ == "__main__":
    sys.exit(main())
