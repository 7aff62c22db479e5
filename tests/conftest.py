"""Shared fixtures: float64 JAX everywhere, headless MuJoCo rendering, resolved problems built once per session, and
synthetic demonstrations for the RL tests."""

from __future__ import annotations

import dataclasses
import functools
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before any test module imports MuJoCo (via brax): GIFs without a display
# One intra-op thread for PyTorch and BLAS in each test process (and the commands tests start): with two xdist
# workers on two cores, two threads each spin against each other; a tiny MLP's backward pass then took 25-140x
# longer than on one thread (measured on this 2-core machine at load 5).
os.environ.setdefault("OMP_NUM_THREADS", "1")
# XLA compiles the tests' programs with its backend optimisation off and the loop emitters of old: the tiny
# fixed-contact interior point then compiled in 34 s instead of 117 s (this 2-core machine, load 9), and the
# suite's time is mostly compiling. The programs compute the same thing (to rounding; tests compare with
# tolerances, and two runs of the same flags bit for bit); commands and benchmarks keep XLA's defaults, and JAX's
# compilation cache keys on these flags, so neither ever loads a test's executable.
TEST_XLA_FLAGS = "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false"
os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {TEST_XLA_FLAGS}".strip()

import jax
import numpy as np
import pytest

from cheetah_jax.compilation import enable_compilation_cache  # noqa: E402

jax.config.update("jax_enable_x64", True)
enable_compilation_cache()  # both xdist workers, and later runs, reuse what one compiled

#: Test modules that compile the same programs, each group run in order by one xdist worker (``--dist loadgroup``):
#: a later module finds the programs in its process (or, for the commands it starts, in the cache) instead of
#: compiling them beside the first one on the other worker. The stock Brax env at batch 1 and 2 (SB3's env check,
#: the RL runs and their renders); the tiny task's fixed-contact interior point (its tests, the relaxed planner's
#: schedule search, and the plans the determinism tests make in fresh processes).
SHARED_PROGRAMS = {
    "stock_brax": ("test_vecenv", "test_rl"),
    "tiny_interior_point": ("test_fixed_contact", "test_relaxed", "test_determinism"),
}
#: The longest groups and modules, longest first: a free worker takes the next one in this order
#: (``--no-loadscope-reorder``), so that no long one starts last while the other worker idles.
LONGEST_FIRST = ("stock_brax", "tiny_interior_point", "test_brax_bridge", "test_seed_program", "test_interruption",
                 "test_experiments", "test_schedule_search", "test_envs", "test_interior_point", "test_exact",
                 "test_runner", "test_compilation")
_GROUP_OF = {module: group for group, modules in SHARED_PROGRAMS.items() for module in modules}


def pytest_collection_modifyitems(config, items):
    """Mark every test with its xdist group (its module's, or its shared-programs group) and put the longest
    groups first, a group's modules in the order of :data:`SHARED_PROGRAMS`."""

    def order(item):
        module = item.module.__name__
        group = _GROUP_OF.get(module, module)
        within = SHARED_PROGRAMS[group].index(module) if group in SHARED_PROGRAMS else 0
        return LONGEST_FIRST.index(group) if group in LONGEST_FIRST else len(LONGEST_FIRST), within

    for item in items:
        item.add_marker(pytest.mark.xdist_group(_GROUP_OF.get(item.module.__name__, item.module.__name__)))
    items.sort(key=order)  # stable: each module's tests keep their order

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


@functools.lru_cache(maxsize=None)
def make_config(task="translate", phases=2, knots=3, contact_per="phase", scheme="euler", terrain="flat",
                angle_deg=0.0, duration=0.6, distance=0.2, speed=0.5, regions=(), swing_clearance=0.0,
                stance="velocity"):
    from cheetah_jax.config import GridConfig, PlanConfig, ProgramConfig, SolverConfig, TaskConfig, TerrainConfig
    from cheetah_jax.robot import resolve_plan_config

    cfg = PlanConfig(
        task=TaskConfig(kind=task, duration=duration, distance=distance, speed=speed),
        grid=GridConfig(phases=phases, knots_per_phase=knots, contact_per=contact_per, scheme=scheme,
                        min_phase_duration=0.05, max_phase_duration=duration),
        terrain=TerrainConfig(kind=terrain, angle_deg=angle_deg, regions=regions),
        program=ProgramConfig(swing_clearance=swing_clearance, stance=stance),
        solver=SolverConfig(time_limit=600.0),  # solvers in tests stop on their own limits; only a hang reaches this
    )
    return resolve_plan_config(cfg)


@functools.lru_cache(maxsize=None)
def make_problem(**kwargs):
    from cheetah_jax.program import Problem

    return Problem.from_config(make_config(**kwargs))


@pytest.fixture(scope="session")
def config_factory():
    return make_config


@pytest.fixture(scope="session")
def problem_factory():
    return make_problem


def replace(obj, **changes):
    return dataclasses.replace(obj, **changes)


def write_synthetic_demos(directory, files=2, steps=300, seed=0):
    """Demonstrations whose action is a fixed smooth function of the observation (a learnable 'expert')."""
    rng = np.random.default_rng(seed)
    weights = rng.normal(size=(17, 6)) / np.sqrt(17)
    for k in range(files):
        obs = rng.normal(size=(steps + 1, 17)).astype(np.float32) * np.linspace(0.2, 3.0, 17)
        actions = np.tanh(obs[:-1] / np.linspace(0.2, 3.0, 17) @ weights)
        np.savez(directory / f"demo_{k}.npz", obs=obs[:-1], actions=actions, rewards=1.0 + 0.1 * rng.normal(size=steps),
                 next_obs=obs[1:], dones=np.zeros(steps, dtype=bool))
    return sorted(str(p) for p in directory.glob("demo_*.npz"))


@pytest.fixture(scope="session")
def demo_paths(tmp_path_factory):
    return write_synthetic_demos(tmp_path_factory.mktemp("demos"))
