"""The same config and seed give the same plan to the last bit, for every solver whose algorithm is deterministic.

Each solver plans the tiny task twice, in two fresh ``cheetah-jax plan`` processes (so nothing is shared but the
config: not a compiled function, not a hash seed), and the two plan files' variables must be equal exactly.
SCIP and Bonmin are left out: their searches are deterministic only when they end before the time limit, which
these tests cannot promise on a shared machine. ``tests/test_relaxed.py::test_same_seed_gives_identical_plan``
checks the relaxed search within one process. Every plan that claims feasibility is also re-checked by the verifier
(this is the suite's end-to-end check of ``cheetah-jax plan``).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cheetah_jax.plan import load_plan
from cheetah_jax.verify import verify

ROOT = Path(__file__).resolve().parents[1]

SOLVERS = {  # test id -> (solver, overrides, config); the tiny task unless one is named
    "relaxed": ("relaxed", [], "tiny.toml"),
    "ipopt": ("ipopt", ["solver.relaxed.starts=2"], "tiny.toml"),
    "fixed_schedule": ("fixed_schedule", ["solver.fixed_schedule.schedule='DD'"], "tiny.toml"),
    "fixed_schedule-jax": ("fixed_schedule", ["solver.fixed_schedule.schedule='DD'",
                                              "solver.fixed_schedule.backend='jax'"], "tiny.toml"),
    # sequences finish in any order; the answer must not depend on it
    "enumerate": ("enumerate", ["solver.enumerate.workers=2"], "tiny.toml"),
    "enumerate-jax": ("enumerate", ["solver.enumerate.backend='jax'", "solver.enumerate.batch=8"], "tiny.toml"),
}


def plan_variables(out: Path, case: str):
    """The status and variables (a ``Variables`` of arrays, or None) of one ``cheetah-jax plan`` process."""
    solver, extra, config = SOLVERS[case]
    settings = ["solver.seed=3", "solver.time_limit=600.0", *extra]  # only a hang reaches the time limit
    overrides = [arg for item in settings for arg in ("--set", item)]
    done = subprocess.run([sys.executable, "-m", "cheetah_jax.cli", "plan", str(ROOT / "configs" / config),
                           "--solver", solver, "--out", str(out), *overrides], capture_output=True, text=True,
                          env={**os.environ, "JAX_PLATFORMS": "cpu"}, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    plan = load_plan(out / "plan.json")
    if plan.status == "feasible":  # a plan that claims feasibility passes the independent verifier
        assert verify(plan).ok
    return plan.status, plan.variables


MUST_SOLVE = {"relaxed", "ipopt", "enumerate", "enumerate-jax"}  # the tiny task is feasible: these find a certified plan
SLOW = {"fixed_schedule-jax"}  # the same compiled fixed-contact solver as enumerate-jax, which stays in the fast suite


@pytest.mark.parametrize("case", [pytest.param(c, marks=pytest.mark.slow) if c in SLOW else c for c in sorted(SOLVERS)])
def test_same_config_and_seed_give_the_same_plan_to_the_last_bit(tmp_path, case):
    status, first = plan_variables(tmp_path / "first", case)
    again, second = plan_variables(tmp_path / "second", case)
    assert status == again and first is not None and second is not None  # `plan` exits 1 without a plan
    if case in MUST_SOLVE:
        assert status == "feasible"
    for name, a, b in zip(first._fields, first, second):
        np.testing.assert_array_equal(np.asarray(a, float), np.asarray(b, float), err_msg=name)
