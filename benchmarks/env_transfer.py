"""Do returns transfer? The same policies in stock Brax ``halfcheetah``, ``halfcheetah_v5`` and MuJoCo ``HalfCheetah-v5``.

Two tables, written to ``<out>/transfer.json`` (with provenance) and ``<out>/transfer.md``:

settings: one trained policy (``--sweep-policy``) on ``halfcheetah_v5`` under each candidate backend/solver setting
          (``mjx`` and ``generalized``, constraint-solver iteration limits), against MuJoCo: mean return, the first
          step with a non-finite observation, the evaluation loop's env steps per second (4 envs, jitted vmapped
          step + policy, after the compiling first step), and raw ``jit(vmap(step))`` throughput at 16 envs with
          random actions (median of 3 blocks of 100 steps, the settings' blocks alternating so they share the load).
transfer: every policy on the three simulators, ``--episodes`` parallel deterministic episodes of ``--steps``:
          the committed policies ``results/warmstart/first_study_stock/best_*.zip``, a uniform random policy, zero action, and the
          bound demonstration's recorded actions (episode i replays demo episode i open loop; as many episodes as
          the demo holds). Random and zero use the same action sequence in every simulator. The column
          ``v5 / MuJoCo`` is the ratio of mean returns; the target is 0.9-1.1 for every trained policy.
Initial states are each simulator's own seeded reset (the same distribution, not the same draws).

    python benchmarks/env_transfer.py [--episodes 8] [--steps 1000] [--out results/envs]
"""

from __future__ import annotations

import argparse
import functools
import glob
import os
import time
from pathlib import Path

import jax
import numpy as np

from cheetah_jax.io import atomic_write_text, provenance, write_json
from cheetah_jax.rl import envs
from cheetah_jax.rl.evaluate import load_policy, make_env, run_episodes
from cheetah_jax.compilation import enable_compilation_cache
from cheetah_jax.rl.vecenv import BraxVecEnv

STOCK, V5, MUJOCO = "brax halfcheetah", "brax halfcheetah_v5", "mujoco HalfCheetah-v5"
CANDIDATES = (  # (backend, constraint-solver iterations, line-search iterations)
    ("mjx", 100, 50), ("mjx", 4, 4), ("mjx", 1, 1), ("generalized", 100, 50), ("generalized", 10, 50))


class OpenLoop:
    """A fixed action sequence behind SB3's ``predict``: step t returns ``actions[t]`` (shape ``T x n x 6``)."""

    def __init__(self, actions: np.ndarray):
        self.actions, self.t = actions, 0

    def predict(self, obs, deterministic=True):
        action = self.actions[min(self.t, len(self.actions) - 1)]
        self.t += 1
        return action, None


def open_loop_policies(episodes: int, steps: int, demo: Path, seed: int) -> dict[str, np.ndarray]:
    """Action sequences ``T x n x 6``: uniform random, zero, and the demonstration's episodes."""
    random = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(steps, episodes, 6)).astype(np.float32)
    recorded = np.load(demo)
    ends = np.flatnonzero(recorded["dones"].astype(bool) | recorded["truncations"].astype(bool)) + 1  # episode boundaries
    actions = np.stack([a for a in np.split(recorded["actions"], ends) if len(a)], axis=1)[:steps]
    return {"random": random, "zero": np.zeros_like(random), f"demo {demo.parent.name}": actions}


@functools.lru_cache(maxsize=None)
def vector_env(simulator: str, episodes: int, steps: int, backend: str | None, env_kwargs: tuple):
    """One vector env per setting, reused across policies (each new Brax env is traced and compiled again)."""
    if simulator == MUJOCO:
        return make_env("mujoco", episodes, steps)
    return BraxVecEnv(episodes, max_episode_steps=steps, env_name=simulator.split()[1], backend=backend,
                      env_kwargs=dict(env_kwargs))


def evaluate(policy, simulator: str, episodes: int, steps: int, seed: int, backend: str | None = None,
             **env_kwargs) -> dict:
    """Mean return etc. of ``policy`` (a policy file or an action sequence) in one simulator, timed."""
    if isinstance(policy, np.ndarray):
        model, stats, episodes = OpenLoop(policy), None, policy.shape[1]
    else:
        model, stats = load_policy(policy)
    venv = vector_env(simulator, episodes, steps, backend, tuple(sorted(env_kwargs.items())))
    finite, clock = [], []  # per vector step: were all observations finite, when did it end

    def check(env) -> None:
        finite.append(not isinstance(env, BraxVecEnv) or bool(np.isfinite(np.asarray(env.state.obs)).all()))
        clock.append(time.perf_counter())

    try:
        result = run_episodes(model, venv, stats, seed, on_step=check)
    except ValueError as error:  # SB3's policy refuses NaN observations: the simulation blew up
        result = {"mean_return": float("nan"), "error": str(error).splitlines()[0]}
    result["first_nonfinite_step"] = finite.index(False) + 1 if False in finite else None
    # after the first step (which compiles), the loop's env steps per second
    result["steps_per_s"] = episodes * (len(clock) - 1) / (clock[-1] - clock[0]) if len(clock) > 1 else float("nan")
    result["load_average"] = os.getloadavg()[0]
    return result


def throughput(candidates, num_envs: int = 16, steps: int = 100, repeats: int = 3, seed: int = 0) -> list[float]:
    """Median env steps/s of raw ``jit(vmap(step))`` stepping with random actions, blocks alternating over settings."""
    actions = jax.numpy.asarray(np.random.default_rng(seed).uniform(-1, 1, (num_envs, 6)).astype(np.float32))
    loops = []
    for backend, iterations, ls_iterations in candidates:
        env = envs.HalfcheetahV5(backend=backend, iterations=iterations, ls_iterations=ls_iterations)
        step = jax.jit(jax.vmap(env.step))
        state = step(jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(seed), num_envs)), actions)
        loops.append([step, state])
    rates = [[] for _ in candidates]
    for _ in range(repeats):
        for loop, rate in zip(loops, rates):
            step, state = loop
            state.obs.block_until_ready()
            started = time.perf_counter()
            for _ in range(steps):
                state = step(state, actions)
                state.obs.block_until_ready()
            rate.append(num_envs * steps / (time.perf_counter() - started))
            loop[1] = state
    return [float(np.median(rate)) for rate in rates]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--policies", default="results/warmstart/first_study_stock/best_*.zip")
    parser.add_argument("--demo", type=Path, default=Path("results/demos/bound/bound_v1.2/demo.npz"))
    parser.add_argument("--sweep-policy", default="results/warmstart/first_study_stock/best_ppo_scratch.zip")
    parser.add_argument("--sweep-steps", type=int, default=300)
    parser.add_argument("--out", type=Path, default=Path("results/envs"))
    args = parser.parse_args()
    enable_compilation_cache()
    started = time.perf_counter()

    settings = [{"backend": "mujoco (reference)", **evaluate(args.sweep_policy, MUJOCO, 4, args.sweep_steps, args.seed)}]
    for backend, iterations, ls_iterations in CANDIDATES:
        row = evaluate(args.sweep_policy, V5, 4, args.sweep_steps, args.seed, backend=backend,
                       iterations=iterations, ls_iterations=ls_iterations)
        settings.append({"backend": backend, "iterations": iterations, "ls_iterations": ls_iterations, **row})
        print(f"{backend} {iterations}/{ls_iterations}: return {row['mean_return']:.1f}, "
              f"non-finite at {row['first_nonfinite_step']}, {row['steps_per_s']:.0f} steps/s", flush=True)

    for row, rate in zip(settings[1:], throughput(CANDIDATES, seed=args.seed)):
        row["raw_steps_per_s_16_envs"] = rate
    policies = {Path(p).stem: p for p in sorted(glob.glob(args.policies))}
    policies.update(open_loop_policies(args.episodes, args.steps, args.demo, args.seed))
    transfer = {}
    for name, policy in policies.items():
        transfer[name] = {sim: evaluate(policy, sim, args.episodes, args.steps, args.seed) for sim in (STOCK, V5, MUJOCO)}
        print(name, {sim: round(r["mean_return"], 1) for sim, r in transfer[name].items()}, flush=True)

    write_json(args.out / "transfer.json", {
        "command": "python benchmarks/env_transfer.py " + " ".join(
            f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items()),
        "chosen": {"backend": envs.BACKEND, "iterations": envs.SOLVER_ITERATIONS,
                   "ls_iterations": envs.SOLVER_LS_ITERATIONS},
        "settings": settings, "transfer": transfer, "wall_s": time.perf_counter() - started,
        "provenance": provenance()})
    atomic_write_text(args.out / "transfer.md", markdown(settings, transfer, args))


def markdown(settings: list[dict], transfer: dict, args) -> str:
    lines = [f"### Backend and solver settings: `{args.sweep_policy}`, 4 episodes x {args.sweep_steps} steps", "",
             "| backend | iterations | line search | mean return | first non-finite step | env steps/s, 4 envs "
             "+ policy | raw env steps/s, 16 envs | load |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for row in settings:
        raw = row.get("raw_steps_per_s_16_envs")
        lines.append(f"| {row['backend']} | {row.get('iterations', '')} | {row.get('ls_iterations', '')} | "
                     f"{row['mean_return']:.1f} | {row['first_nonfinite_step'] or '-'} | {row['steps_per_s']:.0f} | "
                     f"{'' if raw is None else f'{raw:.0f}'} | {row['load_average']:.1f} |")
    lines += ["", f"### Transfer: mean return +- std over {args.episodes} episodes x {args.steps} steps "
              "(demo: its own episodes); mean forward speed in m/s", "",
              f"| policy | {STOCK} | {V5} | {MUJOCO} | v5 / MuJoCo |", "|---|---:|---:|---:|---:|"]
    for name, by_sim in transfer.items():
        cells = [f"{r['mean_return']:.0f} +- {r.get('std_return', float('nan')):.0f} "
                 f"({r.get('mean_forward_speed', float('nan')):.2f})" for r in by_sim.values()]
        ratio = by_sim[V5]["mean_return"] / by_sim[MUJOCO]["mean_return"]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {ratio:.3f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
