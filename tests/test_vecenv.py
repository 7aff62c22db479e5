"""BraxVecEnv: SB3's checks, truncation with terminal observations, fresh resets, seeding, wrappers, reward."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.vec_env import VecCheckNan, VecMonitor, VecNormalize

from cheetah_jax.rl.vecenv import BraxGymEnv, BraxVecEnv

EPISODE = 5



@pytest.fixture(scope="module")
def venv():
    return BraxVecEnv(2, seed=0, max_episode_steps=EPISODE)


def zeros(venv):
    return np.zeros((venv.num_envs, venv.action_space.shape[0]), dtype=np.float32)


def test_single_env_passes_sb3_check_env():
    env = BraxGymEnv(max_episode_steps=EPISODE)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        check_env(env, warn=True)


def test_truncates_with_terminal_observation_and_fresh_resets(venv):
    first_obs = venv.reset()
    assert first_obs.shape == (2, 17) and first_obs.dtype == np.float32
    assert not np.allclose(first_obs[0], first_obs[1]), "each env needs its own random reset"
    for t in range(1, EPISODE + 1):
        obs, rewards, dones, infos = venv.step(zeros(venv))
        if t < EPISODE:
            assert not dones.any()
            assert all("terminal_observation" not in info for info in infos)
            last = obs
    assert dones.all()
    for i, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        terminal = info["terminal_observation"]
        assert terminal.shape == (17,)
        assert not np.allclose(terminal, last[i]), "terminal observation is the state after the last step"
        assert not np.allclose(obs[i], terminal), "the returned observation starts the next episode"
        assert not np.allclose(obs[i], first_obs[i]), "a new episode gets a fresh random reset"
    assert (venv.episode_steps == 0).all()
    obs, _, dones, _ = venv.step(zeros(venv))
    assert not dones.any()


def test_seed_makes_resets_reproducible(venv):
    venv.seed(3)
    a = venv.reset()
    venv.seed(3)
    b = venv.reset()
    venv.seed(4)
    c = venv.reset()
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_reward_is_forward_velocity_minus_control_cost(venv):
    venv.reset()
    actions = np.full((2, 6), 0.5, dtype=np.float32)
    _, rewards, _, infos = venv.step(actions)
    expected = np.array([info["x_velocity"] for info in infos]) - 0.1 * np.sum(actions**2, axis=1)
    np.testing.assert_allclose(rewards, expected, rtol=1e-5, atol=1e-5)


def test_works_under_vecmonitor_and_vecnormalize(venv):
    wrapped = VecNormalize(VecMonitor(VecCheckNan(venv, raise_exception=True)), gamma=0.99)
    wrapped.reset()
    episodes = []
    for _ in range(EPISODE):
        obs, rewards, dones, infos = wrapped.step(np.random.default_rng(0).uniform(-1, 1, (2, 6)))
        episodes += [info["episode"] for info in infos if "episode" in info]
    assert dones.all() and np.isfinite(obs).all()
    assert [e["l"] for e in episodes] == [EPISODE, EPISODE]
    assert all(np.abs(info["terminal_observation"]).max() <= wrapped.clip_obs for info in infos)
