"""Where the time of one ``cheetah-jax evaluate`` call goes: each phase timed on its own, printed as a table.

Runs the phases of ``evaluate_policy`` one after another in this process (imports, policy load, Brax env build,
reset compile, first step = step compile, the remaining steps, the end-of-episode reset, MuJoCo's episodes, the
GIF). Start it with an empty JAX cache (``HOME=$(mktemp -d)``) to see a fresh clone's compile times.

    HOME=$(mktemp -d) python benchmarks/evaluate_timing.py results/warmstart/first_study_stock/best_ppo_scratch.zip --episodes 2 \
        --steps 300 [--out results/evaluate/timing_fresh.md]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
started = time.perf_counter()

from cheetah_jax.io import atomic_write_text  # noqa: E402
from cheetah_jax.rl import evaluate  # noqa: E402
from cheetah_jax.compilation import enable_compilation_cache  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy")
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--env", default="halfcheetah")
    parser.add_argument("--out", type=Path, help="also write the table (markdown) to this file")
    args = parser.parse_args()
    cache = Path.home() / ".cache" / "cheetah_jax" / "jax"
    cache_was_warm = cache.is_dir() and any(cache.iterdir())
    enable_compilation_cache(cache)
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
    with tempfile.TemporaryDirectory() as tmp:
        recorder = evaluate.Recorder(f"{tmp}/x.gif")

        def step():
            nonlocal obs
            actions, _ = model.predict(stats.normalize_obs(obs), deterministic=True)
            obs, _, dones, _ = venv.step(actions)
            recorder(venv)
            return dones

        timed("brax first step (compile)", step)
        timed(f"brax steps 2..{args.steps - 1}", lambda: [step() for _ in range(args.steps - 2)])
        timed("brax last step (+ end-of-episode reset)", step)
        mujoco = timed("mujoco env build", lambda: evaluate.make_env("mujoco", args.episodes, args.steps))
        timed(f"mujoco {args.steps} steps", lambda: evaluate.run_episodes(model, mujoco, stats, seed=0))
        timed(f"gif ({len(recorder.frames[::2])} frames)", recorder.write)

    total = time.perf_counter() - started
    lines = ["| phase | s |", "|---|---:|"] + [f"| {name} | {seconds:.2f} |" for name, seconds in phases]
    lines += [f"| **total** | **{total:.2f}** |", "", f"load average (1 min) at the end: {os.getloadavg()[0]:.2f}; "
              f"JAX cache: {'empty at start' if not cache_was_warm else 'warm'}"]
    print("\n".join(lines))
    if args.out:
        atomic_write_text(args.out, f"`{' '.join(sys.argv)}`\n\n" + "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
