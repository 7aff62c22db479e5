"""Evaluate a trained policy: one episode per environment, in a Brax half-cheetah or in Gymnasium's MuJoCo ``HalfCheetah-v5``.

A policy file is an SB3 ``.zip`` with its ``VecNormalize`` statistics next to it (same name, ``.pkl``).
The policy acts on normalised observations ``clip((s - mu) / sqrt(var + eps))`` with the frozen
training statistics; the return is the sum of the *raw* rewards ``r_t = v_x - 0.1 |a_t|^2`` over the
episode, and the forward speed the mean of ``v_x`` (the torso's forward velocity, ``info["x_velocity"]``
in both simulators). With ``deterministic=True`` and a fixed seed the result is reproducible.
"""

from __future__ import annotations

import json
import pickle
import sys
import time
import zipfile
from pathlib import Path
from typing import Callable, Sequence

import gymnasium as gym
import jax
import numpy as np
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.save_util import json_to_data
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecNormalize
from stable_baselines3.sac.policies import SACPolicy
from tqdm import tqdm

from cheetah_jax import render
from cheetah_jax.config import ConfigError
from cheetah_jax.io import atomic_write_text
from cheetah_jax.rl.vecenv import ENV_NAME, BraxVecEnv

SIMULATORS = ("brax", "mujoco")
MUJOCO_ENV_ID = "HalfCheetah-v5"


def run_episodes(
    model: BaseAlgorithm,
    venv: VecEnv,
    stats: VecNormalize | None,
    seed: int,
    deterministic: bool = True,
    on_step: Callable[[VecEnv], None] | None = None,
    progress: str | None = None,
) -> dict:
    """Run one episode in every env of ``venv``; returns per-episode returns, lengths and forward speeds.

    ``progress``: if given, a tqdm bar with this label counts the steps on stderr.
    """
    venv.seed(seed)
    obs = venv.reset()
    n = venv.num_envs
    returns, speed_sums, lengths = np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.int64)
    active = np.ones(n, dtype=bool)
    with tqdm(desc=progress, unit="step", disable=progress is None, mininterval=2, leave=True) as bar:
        while active.any():
            policy_obs = stats.normalize_obs(obs) if stats is not None else obs
            actions, _ = model.predict(policy_obs, deterministic=deterministic)
            obs, rewards, dones, infos = venv.step(actions)
            returns += np.where(active, rewards, 0.0)
            speed_sums += np.where(active, [info["x_velocity"] for info in infos], 0.0)
            lengths += active
            if on_step is not None:
                on_step(venv)
            active &= ~dones
            bar.update()
    speeds = speed_sums / lengths
    return {
        "returns": returns.tolist(),
        "lengths": lengths.tolist(),
        "forward_speeds": speeds.tolist(),
        "mean_return": float(returns.mean()),
        "std_return": float(returns.std()),
        "mean_forward_speed": float(speeds.mean()),
    }


def evaluate_model(model: BaseAlgorithm, eval_env: VecEnv, stats: VecNormalize, seed: int) -> dict:
    """Deterministic evaluation during training, on ``eval_env`` with the current (frozen) training statistics."""
    return run_episodes(model, eval_env, stats, seed)


def load_policy(path: str | Path) -> tuple[BaseAlgorithm, VecNormalize | None]:
    """Load an SB3 policy ``.zip`` (PPO or SAC, read from the file) and its ``.pkl`` statistics if present."""
    path = Path(path)
    if not path.is_file() or path.suffix != ".zip":
        raise ConfigError(f"policy '{path}' is not an existing SB3 .zip file: pass e.g. results/warmstart/first_study_stock/best_ppo_scratch.zip")
    try:
        with zipfile.ZipFile(path) as archive:
            policy_class = json_to_data(archive.read("data").decode())["policy_class"]
        is_sac = issubclass(policy_class, SACPolicy)
    except (zipfile.BadZipFile, KeyError, TypeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"policy '{path}' is not an SB3 policy file ({type(exc).__name__}: {exc}): pass a .zip "
                          "saved by `cheetah-jax train`") from None
    algorithm = SAC if is_sac else PPO
    model = algorithm.load(path, device="cpu")
    stats_path = path.with_suffix(".pkl")
    stats = None
    if stats_path.is_file():
        with open(stats_path, "rb") as handle:
            stats = pickle.load(handle)
        stats.training = False
    return model, stats


def make_env(simulator: str, episodes: int, max_episode_steps: int = 1000, env_name: str = ENV_NAME) -> VecEnv:
    """``episodes`` parallel envs: the Brax environment ``env_name`` or MuJoCo's ``HalfCheetah-v5``."""
    if simulator == "brax":
        return BraxVecEnv(episodes, max_episode_steps=max_episode_steps, env_name=env_name)
    if simulator == "mujoco":
        return DummyVecEnv([lambda: gym.make(MUJOCO_ENV_ID, max_episode_steps=max_episode_steps)] * episodes)
    raise ConfigError(f"simulator '{simulator}' is unknown: choose one of {list(SIMULATORS)}")


class Recorder:
    """``on_step`` callback of :func:`run_episodes` that keeps env 0 of a ``BraxVecEnv`` and writes it to ``out``.

    ``.html``: brax's viewer, from the full pipeline states; ``.gif``: every second step drawn on an endless floor
    with distance markers (:mod:`cheetah_jax.render`), from ``qpos`` alone.
    """

    def __init__(self, out: str | Path):
        self.out = Path(out)
        if self.out.suffix not in (".html", ".gif"):
            raise ConfigError(f"--render '{out}' must end in .html or .gif")
        self.frames: list = []
        self.venv: BraxVecEnv | None = None

    def __call__(self, venv: BraxVecEnv) -> None:
        self.venv = venv
        state = venv.state.pipeline_state
        self.frames.append(state if self.out.suffix == ".html" else np.asarray(state.q)[0])

    def write(self) -> None:
        env = self.venv.env
        # The state after an episode's last step is already the next episode's reset (BraxVecEnv resets at once).
        frames = self.frames[: self.venv.max_episode_steps - 1] or self.frames
        if self.out.suffix == ".html":
            from brax.io import html

            atomic_write_text(self.out, html.render(env.sys, [jax.tree.map(lambda x: x[0], s) for s in frames]))
        else:
            dt = 2 * float(env.dt)
            render.write_gif(self.out, render.render_frames(env.sys.mj_model, np.stack(frames[::2]), dt), dt)


def _say(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def evaluate_policy(policy: str | Path, episodes: int, seed: int = 0, simulators: Sequence[str] = SIMULATORS,
                    max_episode_steps: int = 1000, env_name: str = ENV_NAME,
                    render_to: str | Path | None = None) -> dict:
    """Evaluate the policy file in each simulator (``episodes`` parallel episodes each); returns results by simulator.

    With ``render_to`` the first Brax episode is also drawn to that file (Brax is run for it if it is not among
    ``simulators``). Progress (one line per phase, a step counter per simulator) goes to stderr.
    """
    if episodes < 1:
        raise ConfigError(f"--episodes {episodes} is impossible: it must be >= 1")
    recorder = Recorder(render_to) if render_to is not None else None
    started = time.perf_counter()
    model, stats = load_policy(policy)
    results = {}
    runs = list(simulators) + (["brax"] if render_to is not None and "brax" not in simulators else [])
    for simulator in runs:
        n = episodes if simulator in simulators else 1
        label = f"brax {env_name}" if simulator == "brax" else MUJOCO_ENV_ID
        _say(f"[{time.perf_counter() - started:5.1f} s] {label}: {n} episodes of {max_episode_steps} steps"
             + (" (the first step compiles; later runs read ~/.cache/cheetah_jax)" if simulator == "brax" else ""))
        venv = make_env(simulator, n, max_episode_steps, env_name)
        record = recorder if simulator == "brax" else None
        result = run_episodes(model, venv, stats, seed, on_step=record, progress=label)
        if simulator in simulators:
            results[simulator] = result
        if record is not None:
            _say(f"[{time.perf_counter() - started:5.1f} s] rendering episode 0 to {render_to}")
            recorder.write()
    _say(f"[{time.perf_counter() - started:5.1f} s] done")
    return results
