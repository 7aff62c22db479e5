"""Evaluate a trained policy: one episode per environment, in Brax or in Gymnasium's MuJoCo ``HalfCheetah-v5``.

A policy file is an SB3 ``.zip`` with its ``VecNormalize`` statistics next to it (same name, ``.pkl``).
The policy acts on normalised observations ``clip((s - mu) / sqrt(var + eps))`` with the frozen
training statistics; the return is the sum of the *raw* rewards ``r_t = v_x - 0.1 |a_t|^2`` over the
episode, and the forward speed the mean of ``v_x`` (the torso's forward velocity, ``info["x_velocity"]``
in both simulators). With ``deterministic=True`` and a fixed seed the result is reproducible.
"""

from __future__ import annotations

import io
import json
import pickle
import zipfile
from pathlib import Path
from typing import Callable

import gymnasium as gym
import jax
import numpy as np
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecNormalize

from cheetah_jax.config import ConfigError
from cheetah_jax.io import atomic_write_bytes, atomic_write_text
from cheetah_jax.rl.vecenv import BraxVecEnv

SIMULATORS = ("brax", "mujoco")
MUJOCO_ENV_ID = "HalfCheetah-v5"


def run_episodes(
    model: BaseAlgorithm,
    venv: VecEnv,
    stats: VecNormalize | None,
    seed: int,
    deterministic: bool = True,
    on_step: Callable[[VecEnv], None] | None = None,
) -> dict:
    """Run one episode in every env of ``venv``; returns per-episode returns, lengths and forward speeds."""
    venv.seed(seed)
    obs = venv.reset()
    n = venv.num_envs
    returns, speed_sums, lengths = np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.int64)
    active = np.ones(n, dtype=bool)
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
        raise ConfigError(f"policy '{path}' is not an existing SB3 .zip file: pass e.g. results/warmstart/*.zip")
    try:
        with zipfile.ZipFile(path) as archive:
            module = json.loads(archive.read("data"))["policy_class"]["__module__"]
    except (zipfile.BadZipFile, KeyError, TypeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"policy '{path}' is not an SB3 policy file ({type(exc).__name__}: {exc}): pass a .zip "
                          "saved by `cheetah-jax train`") from None
    algorithm = SAC if ".sac." in module else PPO
    model = algorithm.load(path, device="cpu")
    stats_path = path.with_suffix(".pkl")
    stats = None
    if stats_path.is_file():
        with open(stats_path, "rb") as handle:
            stats = pickle.load(handle)
        stats.training = False
    return model, stats


def make_env(simulator: str, episodes: int, max_episode_steps: int = 1000) -> VecEnv:
    """``episodes`` parallel envs of the Brax half-cheetah or MuJoCo's ``HalfCheetah-v5``."""
    if simulator == "brax":
        return BraxVecEnv(episodes, max_episode_steps=max_episode_steps)
    if simulator == "mujoco":
        return DummyVecEnv([lambda: gym.make(MUJOCO_ENV_ID, max_episode_steps=max_episode_steps)] * episodes)
    raise ConfigError(f"simulator '{simulator}' is unknown: choose one of {list(SIMULATORS)}")


def render_rollout(model: BaseAlgorithm, stats: VecNormalize | None, out: str | Path, seed: int,
                   max_episode_steps: int = 1000) -> dict:
    """Roll out one Brax episode and write it as brax's HTML viewer (``.html``) or an animated ``.gif``."""
    out = Path(out)
    if out.suffix not in (".html", ".gif"):
        raise ConfigError(f"--render '{out}' must end in .html or .gif")
    venv = BraxVecEnv(1, max_episode_steps=max_episode_steps)
    states = []
    result = run_episodes(model, venv, stats, seed,
                          on_step=lambda env: states.append(jax.tree.map(lambda x: x[0], env.state.pipeline_state)))
    if out.suffix == ".html":
        from brax.io import html

        atomic_write_text(out, html.render(venv.env.sys, states))
    else:
        from brax.io import image
        from PIL import Image

        frames = [Image.fromarray(frame) for frame in
                  image.render_array(venv.env.sys, states[::2], height=240, width=320, camera="track")]
        buffer = io.BytesIO()
        frames[0].save(buffer, format="GIF", save_all=True, append_images=frames[1:],
                       duration=round(1000 * 2 * float(venv.env.dt)), loop=0)
        atomic_write_bytes(out, buffer.getvalue())
    return result
