"""Where the time of one ``cheetah-jax evaluate`` call goes: each phase timed on its own, printed as a table.

Runs the phases of ``evaluate_policy`` one after another in this process (imports, policy load, Brax env build,
reset compile, first step = step compile, the remaining steps, the end-of-episode reset, MuJoCo's episodes, the
GIF). Start it with an empty JAX cache (``HOME=$(mktemp -d)``) to see a fresh clone's compile times.

    python benchmarks/evaluate_timing.py results/warmstart/best_ppo_scratch.zip --episodes 2 --steps 300
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")
started = time.perf_counter()
import numpy as np  # noqa: E402

from cheetah_jax.rl import evaluate  # noqa: E402
from cheetah_jax.rl.vecenv import enable_compilation_cache  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy")
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--env", default="halfcheetah")
    args = parser.parse_args()
    enable_compilation_cache()
    phases = [("imports", time.perf_counter() - started)]

    def timed(name, fn):
        t = time.perf_counter()
        value = fn()
        phases.append((name, time.perf_counter() - t))
        return value

    model, stats = timed("load policy", lambda: evaluate.load_policy(args.policy))
    venv = timed("brax env build (trace shapes)", lambda: evaluate.make_env("brax", args.episodes, args.steps,
                                                                           args.env))
    obs = timed("brax reset (compile)", venv.reset)
    states = []

    def step():
        nonlocal obs
        actions, _ = model.predict(stats.normalize_obs(obs), deterministic=True)
        obs, _, dones, _ = venv.step(actions)
        states.append(venv.state.pipeline_state)
        return dones

    timed("brax first step (compile)", step)
    timed(f"brax steps 2..{args.steps - 1}", lambda: [step() for _ in range(args.steps - 2)])
    timed("brax last step (+ end-of-episode reset)", step)
    mujoco = timed("mujoco env build", lambda: evaluate.make_env("mujoco", args.episodes, args.steps))
    timed(f"mujoco {args.steps} steps", lambda: evaluate.run_episodes(model, mujoco, stats, seed=0))
    with tempfile.TemporaryDirectory() as tmp:
        timed(f"gif ({len(states[::2])} frames)", lambda: evaluate.write_render(f"{tmp}/x.gif", venv, states))
    total = time.perf_counter() - started
    for name, seconds in phases:
        print(f"{name:42s} {seconds:7.2f} s")
    print(f"{'total':42s} {total:7.2f} s   (load average {os.getloadavg()[0]:.2f})")
    assert np.isfinite(obs).all()


if __name__ == "__main__":
    main()
