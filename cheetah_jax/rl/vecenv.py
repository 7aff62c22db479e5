"""A Stable-Baselines3 ``VecEnv`` over ``jax.jit(jax.vmap(...))`` of a Brax environment.

All ``num_envs`` copies of the Brax environment advance in one jitted, vmapped call per step. Episodes
never terminate in the half-cheetah; they are *truncated* after ``max_episode_steps`` steps. At a
truncation SB3 expects the step to return the first observation of the *next* episode, with the last
observation of the finished one in ``infos[i]["terminal_observation"]`` and
``infos[i]["TimeLimit.truncated"] = True`` (so that PPO/SAC bootstrap the value of that observation
instead of treating it as terminal).

Brax's own ``AutoResetWrapper`` does not fit: it restarts every slot from one stored initial state and
overwrites the terminal observation. Here each finished slot gets a *fresh* random reset: the key is
split once per reset call and once more per slot, ``s_i <- reset(k_i)`` where done, ``s_i`` otherwise.
Resets are separate jitted calls made only on the (rare) steps where some episode ends (a reset of every slot,
the same compiled program as ``reset()``, then a cheap select), so an ordinary step costs one vmapped Brax step
plus the host transfer of observations and rewards.

Seeding: ``BraxVecEnv(seed=s)`` or ``venv.seed(s)`` followed by ``reset()`` start the key chain at
``PRNGKey(s)``; the same seed and actions give the same trajectories.

Every ``BraxVecEnv`` of one environment (name, backend, constructor arguments) shares one Brax env and one pair of
jitted reset/step functions (:func:`vmapped_env`): tracing a Brax step takes seconds, and a training run's
evaluation env, a resumed run and an evaluation of its policy would otherwise each trace it again.
"""

from __future__ import annotations

import functools
from typing import Any

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from brax import envs
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

ENV_NAME = "halfcheetah"
MAX_EPISODE_STEPS = 1000


def make_brax_env(env_name: str = ENV_NAME, backend: str | None = None, **env_kwargs) -> envs.Env:
    """The raw registered Brax environment ``env_name`` (no wrappers: ``BraxVecEnv`` handles episode length and
    resets) on ``backend``, or on the environment's own default backend (``generalized`` for ``halfcheetah``);
    ``env_kwargs`` go to its constructor (e.g. ``iterations`` of ``halfcheetah_v5``)."""
    try:
        return envs.get_environment(env_name, **({} if backend is None else {"backend": backend}), **env_kwargs)
    except KeyError:
        raise ValueError(f"Brax environment '{env_name}' is not registered (import cheetah_jax.rl registers "
                         f"halfcheetah_v5)") from None


@jax.jit
def _select_where(done: jax.Array, new: Any, old: Any) -> Any:
    """Leaf-wise ``where(done_i, new_i, old_i)`` over the leading (environment) axis of two pytrees."""

    def select(a, b):
        return jnp.where(done.reshape(done.shape + (1,) * (a.ndim - 1)), a, b)

    return jax.tree.map(select, new, old)


@functools.lru_cache(maxsize=None)
def vmapped_env(env_name: str, backend: str | None, env_kwargs: tuple = ()) -> tuple[envs.Env, Any, Any]:
    """The Brax env ``env_name`` and its jitted ``vmap(reset)``, ``vmap(step)``, one per environment per process
    (``env_kwargs``: sorted ``(name, value)`` pairs); a batch size seen before reuses its compiled program."""
    env = make_brax_env(env_name, backend, **dict(env_kwargs))
    return env, jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))


class BraxVecEnv(VecEnv):
    """``num_envs`` vmapped copies of a Brax environment behind SB3's ``VecEnv`` interface."""

    def __init__(
        self,
        num_envs: int = 16,
        seed: int = 0,
        max_episode_steps: int = MAX_EPISODE_STEPS,
        env_name: str = ENV_NAME,
        backend: str | None = None,
        env_kwargs: dict | None = None,
    ):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        self.env, self._reset, self._step = vmapped_env(env_name, backend, tuple(sorted((env_kwargs or {}).items())))
        self.max_episode_steps = max_episode_steps
        self.render_mode = None
        self.num_envs = num_envs  # get_attr in VecEnv.__init__ needs it
        self._key = jax.random.PRNGKey(seed)
        # Shapes by tracing, not by running: brax's ``env.observation_size`` runs reset op by op (~10 s).
        observation_size = jax.eval_shape(self._reset, self._next_keys()).obs.shape[-1]
        self._key = jax.random.PRNGKey(seed)
        observation_space = spaces.Box(-np.inf, np.inf, (observation_size,), np.float32)
        action_space = spaces.Box(-1.0, 1.0, (self.env.action_size,), np.float32)
        super().__init__(num_envs, observation_space, action_space)
        self._state = None
        self._actions = None
        self.episode_steps = np.zeros(num_envs, dtype=np.int64)

    @property
    def state(self) -> envs.State:
        """The batched Brax state (leading axis = environment); for rendering and diagnostics."""
        if self._state is None:
            raise RuntimeError("call reset() before reading the state")
        return self._state

    def snapshot(self) -> tuple:
        """Everything the next steps depend on (Brax states, key, episode step counts), for a checkpoint."""
        return self._state, self._key, self.episode_steps.copy()

    def restore(self, snapshot: tuple) -> None:
        """Continue exactly where :meth:`snapshot` was taken."""
        self._state, self._key, steps = snapshot
        self.episode_steps = np.array(steps)

    def _next_keys(self) -> jax.Array:
        self._key, key = jax.random.split(self._key)
        return jax.random.split(key, self.num_envs)

    def reset(self) -> np.ndarray:
        if self._seeds[0] is not None:
            self._key = jax.random.PRNGKey(self._seeds[0])
        self._reset_seeds()
        self._reset_options()
        self._state = self._reset(self._next_keys())
        self.episode_steps[:] = 0
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return np.array(self._state.obs, dtype=np.float32)

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, -1)
        self._actions = np.clip(actions, -1.0, 1.0)

    def step_wait(self) -> VecEnvStepReturn:
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        self._state = self._step(self._state, self._actions)
        obs = np.array(self._state.obs, dtype=np.float32)
        rewards = np.array(self._state.reward, dtype=np.float32)
        x_velocity = np.array(self._state.metrics["x_velocity"])
        self.episode_steps += 1
        dones = self.episode_steps >= self.max_episode_steps
        infos: list[dict[str, Any]] = [{"x_velocity": float(v)} for v in x_velocity]
        if dones.any():
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["TimeLimit.truncated"] = True
            self._state = _select_where(jnp.asarray(dones), self._reset(self._next_keys()), self._state)
            obs = np.array(self._state.obs, dtype=np.float32)
            self.episode_steps[dones] = 0
        return obs, rewards, dones, infos

    def close(self) -> None:
        self._state = None

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        method = getattr(self, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


class BraxGymEnv(gym.Env):
    """One Brax environment as a ``gymnasium.Env`` (a ``BraxVecEnv`` of size 1), e.g. for SB3's ``check_env``.

    Truncation is reported gymnasium-style (``truncated=True``); the caller resets.
    """

    metadata = {"render_modes": []}

    def __init__(self, max_episode_steps: int = MAX_EPISODE_STEPS, env_name: str = ENV_NAME,
                 backend: str | None = None):
        self._venv = BraxVecEnv(1, max_episode_steps=max_episode_steps, env_name=env_name, backend=backend)
        self.observation_space = self._venv.observation_space
        self.action_space = self._venv.action_space

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._venv.seed(seed)
        return self._venv.reset()[0], {}

    def step(self, action):
        obs, rewards, dones, infos = self._venv.step(np.asarray(action)[None])
        info = infos[0]
        if dones[0]:
            obs = info.pop("terminal_observation")[None]
        return obs[0], float(rewards[0]), False, bool(dones[0]), info
