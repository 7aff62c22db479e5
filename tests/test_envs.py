"""``halfcheetah_v5``: registered with Brax, the stock task's spaces and reward, Gymnasium's model, stable at rest."""

from __future__ import annotations

import brax.envs
import jax
import numpy as np
import pytest

from cheetah_jax.config import ConfigError
from cheetah_jax.rl import envs
from cheetah_jax.rl.evaluate import make_env
from cheetah_jax.rl.train import RunConfig
from cheetah_jax.rl.vecenv import make_brax_env

REST_STEPS = 50


@pytest.fixture(scope="module")
def stock():
    return make_brax_env("halfcheetah")


@pytest.fixture(scope="module")
def rollout():
    """2 envs: REST_STEPS zero-action steps, then 3 steps of a fixed action; per step (obs, reward, metrics)."""
    venv = make_env("brax", 2, max_episode_steps=100, env_name=envs.ENV_NAME)
    venv.seed(0)
    venv.reset()
    action = np.array([0.5, -0.3, 0.2, -0.5, 0.4, -0.1], dtype=np.float32)
    steps = []
    for t in range(REST_STEPS + 3):
        obs, rewards, _, _ = venv.step(np.zeros((2, 6)) if t < REST_STEPS else np.tile(action, (2, 1)))
        steps.append((obs, rewards, {k: np.asarray(v) for k, v in venv.state.metrics.items()}))
    return venv, action, steps


def test_importing_cheetah_jax_rl_registers_the_environment_on_gymnasiums_model():
    env = brax.envs.get_environment(envs.ENV_NAME)
    assert isinstance(env, envs.HalfcheetahV5) and env.backend == envs.BACKEND
    model = env.sys.mj_model
    assert (model.geom_contype > 0).all(), "every geom collides, as in HalfCheetah-v5"
    assert model.opt.iterations == envs.SOLVER_ITERATIONS


def test_spaces_and_dt_match_the_stock_halfcheetah(stock, rollout):
    venv = rollout[0]
    stock_obs = jax.eval_shape(stock.reset, jax.random.PRNGKey(0)).obs  # brax's observation_size runs reset eagerly
    assert venv.observation_space.shape == stock_obs.shape == (17,)
    assert venv.action_space.shape == (stock.action_size,) == (6,)
    assert float(venv.env.dt) == pytest.approx(float(stock.dt)) and float(stock.dt) == pytest.approx(0.05)


def test_reward_is_forward_velocity_minus_a_tenth_of_the_squared_action(rollout):
    venv, action, steps = rollout
    for (_, _, before), (_, rewards, after) in zip(steps[REST_STEPS - 1:], steps[REST_STEPS:]):
        velocity = (after["x_position"] - before["x_position"]) / float(venv.env.dt)
        np.testing.assert_allclose(after["x_velocity"], velocity, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(rewards, velocity - 0.1 * np.sum(action**2), rtol=1e-4, atol=1e-4)


def test_no_nan_at_rest_and_the_robot_stands_on_the_floor(rollout):
    _, _, steps = rollout
    obs = np.stack([s[0] for s in steps[:REST_STEPS]])
    assert np.isfinite(obs).all()
    height = 0.7 + obs[-1, :, 0]  # torso height = 0.7 + rootz
    assert (height > 0.3).all() and (height < 0.8).all(), height
    assert np.abs(obs[-1, :, 9]).max() < 0.5, "at rest it does not drift forward"


def test_backends_without_joint_springs_and_unknown_envs_are_refused():
    with pytest.raises(ValueError, match="joint springs"):
        envs.HalfcheetahV5(backend="positional")
    with pytest.raises(ValueError, match="not registered"):
        make_brax_env("halfcheetah_v9")
    with pytest.raises(ConfigError, match="run.env"):
        RunConfig(env="halfcheetah_v9").validate()
