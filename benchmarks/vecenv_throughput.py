"""Throughput of ``BraxVecEnv`` against raw ``jax.jit(jax.vmap(env.step))`` stepping of the same Brax env.

raw:    state = step(state, a) on device arrays, blocking on ``state.obs`` every step (one call per step,
        as an RL loop needs the observation before choosing the next action);
vecenv: ``venv.step(a)`` with numpy actions: the same step plus clipping, host transfer of observations,
        rewards and metrics, the info dicts, truncation bookkeeping and (every ``max_episode_steps``) the
        fresh-reset call.
Measurements alternate raw and vecenv blocks so both see the same machine load; reported are env steps
per second (vector steps x num_envs), medians over the repeats, and the ratio vecenv / raw.

    python benchmarks/vecenv_throughput.py [--num-envs 16 64] [--steps 1000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import numpy as np

from cheetah_jax.io import atomic_write_text, provenance, write_json
from cheetah_jax.compilation import enable_compilation_cache
from cheetah_jax.rl.vecenv import BraxVecEnv


def time_raw(venv: BraxVecEnv, actions: np.ndarray, steps: int) -> float:
    step = jax.jit(jax.vmap(venv.env.step))
    state = jax.jit(jax.vmap(venv.env.reset))(jax.random.split(jax.random.PRNGKey(0), venv.num_envs))
    device_actions = jax.numpy.asarray(actions)
    state = step(state, device_actions)
    state.obs.block_until_ready()
    start = time.perf_counter()
    for _ in range(steps):
        state = step(state, device_actions)
        state.obs.block_until_ready()
    return steps * venv.num_envs / (time.perf_counter() - start)


def time_vecenv(venv: BraxVecEnv, actions: np.ndarray, steps: int) -> float:
    venv.reset()
    venv.step(actions)
    start = time.perf_counter()
    for _ in range(steps):
        venv.step(actions)
    return steps * venv.num_envs / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, nargs="+", default=[16, 64])
    parser.add_argument("--steps", type=int, default=1000, help="vector steps per timed block")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--max-episode-steps", type=int, default=1000)
    parser.add_argument("--out", default="results/vecenv")
    args = parser.parse_args()
    enable_compilation_cache()

    rows = []
    for num_envs in args.num_envs:
        venv = BraxVecEnv(num_envs, seed=0, max_episode_steps=args.max_episode_steps)
        actions = np.random.default_rng(0).uniform(-1, 1, (num_envs, venv.action_space.shape[0])).astype(np.float32)
        venv.reset()
        for _ in range(args.max_episode_steps + 1):  # compile step and the reset-at-truncation call
            venv.step(actions)
        raw, wrapped = [], []
        for repeat in range(args.repeats):
            raw.append(time_raw(venv, actions, args.steps))
            wrapped.append(time_vecenv(venv, actions, args.steps))
            print(f"num_envs {num_envs} repeat {repeat}: raw {raw[-1]:.0f} steps/s, vecenv {wrapped[-1]:.0f} steps/s")
        row = {"num_envs": num_envs, "raw_steps_per_s": float(np.median(raw)),
               "vecenv_steps_per_s": float(np.median(wrapped)), "raw_all": raw, "vecenv_all": wrapped}
        row["ratio"] = row["vecenv_steps_per_s"] / row["raw_steps_per_s"]
        rows.append(row)

    out = Path(args.out)
    write_json(out / "throughput.json", {"args": vars(args), "rows": rows, "target_ratio_at_16": 0.8,
                                          "provenance": provenance()})
    lines = ["| num_envs | raw steps/s | VecEnv steps/s | VecEnv / raw |", "|---:|---:|---:|---:|"]
    lines += [f"| {r['num_envs']} | {r['raw_steps_per_s']:.0f} | {r['vecenv_steps_per_s']:.0f} | {r['ratio']:.1%} |"
              for r in rows]
    atomic_write_text(out / "throughput.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
