"""Warm-start RL: discounted returns, behaviour cloning, a tiny resumable training run, deterministic evaluation."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.vec_env import VecNormalize

from cheetah_jax.config import ConfigError
from cheetah_jax.rl import bc
from cheetah_jax.rl.evaluate import evaluate_policy, load_policy, make_env, run_episodes
from cheetah_jax.rl.train import POLICY_FILE, PROGRESS_FILE, STATS_FILE, RunConfig, TrainConfig, WarmStartConfig, train
from cheetah_jax.rl.vecenv import BraxVecEnv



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


@pytest.fixture(scope="module")
def demo_paths(tmp_path_factory):
    return write_synthetic_demos(tmp_path_factory.mktemp("demos"))


@pytest.fixture(scope="module")
def venv():
    return BraxVecEnv(2, seed=0, max_episode_steps=50)


def test_discounted_returns_of_constant_reward_bootstrap_the_tail():
    gamma = 0.9
    rewards = np.full(7, 2.0, dtype=np.float32)
    ends = np.zeros(7, dtype=bool)
    ends[[2, 6]] = True
    np.testing.assert_allclose(bc.discounted_returns(rewards, ends, gamma), 2.0 / (1 - gamma), rtol=1e-6)
    rewards[3:] = 0.0
    returns = bc.discounted_returns(rewards, ends, gamma)
    np.testing.assert_allclose(returns[3:], 0.0)
    np.testing.assert_allclose(returns[:3], 20.0, rtol=1e-6)


def test_split_holdout_keeps_the_end_of_every_file(demo_paths):
    demos = bc.load_demos(demo_paths)
    train_part, held_out = bc.split_holdout(demos, 0.2)
    assert len(train_part.rewards) == 480 and len(held_out.rewards) == 120
    np.testing.assert_array_equal(held_out.obs[:60], demos.obs[240:300])
    assert train_part.ends.sum() == 2 and held_out.ends.sum() == 2


@pytest.mark.parametrize("algorithm", [PPO, SAC])
def test_behaviour_cloning_lowers_held_out_action_error(venv, demo_paths, algorithm):
    env = VecNormalize(venv)
    model = algorithm("MlpPolicy", env, seed=0, device="cpu", policy_kwargs=dict(net_arch=[64, 64]))
    demos = bc.load_demos(demo_paths)
    train_part, held_out = bc.split_holdout(demos, 0.2)
    cfg = bc.BCConfig(epochs=30, batch_size=64, log_std=-1.5)
    bc.init_normalization(env, train_part, cfg.var_floor)
    np.testing.assert_allclose(env.normalize_obs(train_part.obs).mean(axis=0), 0.0, atol=0.1)
    before = bc.action_error(model, env, held_out)
    clone = bc.clone_ppo if algorithm is PPO else bc.clone_sac
    history = clone(model, env, train_part, cfg)
    after = bc.action_error(model, env, held_out)
    assert after < 0.3 * before, (before, after)
    loss = history["actor_nll" if algorithm is PPO else "actor_mse"]
    assert loss[-1] < loss[0]
    if algorithm is PPO:
        assert history["critic_mse"][-1] < history["critic_mse"][0]
        np.testing.assert_allclose(model.policy.log_std.detach().numpy(), -1.5)
        assert model.policy.log_std.requires_grad


def test_sac_replay_buffer_is_prefilled_with_demo_transitions(venv, demo_paths):
    model = SAC("MlpPolicy", VecNormalize(venv), seed=0, device="cpu", buffer_size=1000,
                policy_kwargs=dict(net_arch=[32]))
    demos = bc.load_demos(demo_paths)
    assert bc.prefill_replay_buffer(model, demos) == 600
    assert model.replay_buffer.size() == 300  # per env slot
    np.testing.assert_allclose(model.replay_buffer.observations[:300].reshape(600, 17), demos.obs)


def tiny_config(tmp_path, demo_paths, total, algo="ppo"):
    return TrainConfig(
        run=RunConfig(name=f"tiny_{algo}", algo=algo, total_timesteps=total, num_envs=2, max_episode_steps=50,
                      out_dir=str(tmp_path), eval_every=256, eval_episodes=2, checkpoint_every=256,
                      net_arch=(32, 32)),
        ppo=dataclasses.replace(TrainConfig().ppo, n_steps=64, batch_size=64, n_epochs=2),
        sac=dataclasses.replace(TrainConfig().sac, buffer_size=2000, learning_starts=64, batch_size=32,
                                gradient_steps=1),
        warmstart=WarmStartConfig(enabled=True, demos=tuple(demo_paths), bc=bc.BCConfig(epochs=2)),
    )


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_tiny_warm_run_trains_saves_resumes_and_evaluates_deterministically(tmp_path, demo_paths, algo):
    cfg = tiny_config(tmp_path, demo_paths, 512, algo)
    progress = train(cfg)
    run_dir = cfg.run_dir
    assert run_dir.name == f"tiny_{algo}_warm_s0"
    for name in (POLICY_FILE, STATS_FILE, PROGRESS_FILE):
        assert (run_dir / name).is_file()
    saved = json.loads((run_dir / PROGRESS_FILE).read_text())
    assert saved["timesteps"] >= 512 and saved["warm_start"]["held_out_steps"] == 120
    assert [e["timesteps"] for e in progress["evaluations"]][:3] == [0, 256, 512]

    resumed = train(dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, total_timesteps=1024)))
    assert resumed["evaluations"][:3] == progress["evaluations"][:3]
    assert json.loads((run_dir / PROGRESS_FILE).read_text())["timesteps"] >= 1024

    model, stats = load_policy(run_dir / POLICY_FILE)
    assert isinstance(model, PPO if algo == "ppo" else SAC) and not stats.training
    brax_env = make_env("brax", 2, max_episode_steps=50)
    first = run_episodes(model, brax_env, stats, seed=7)
    second = run_episodes(model, brax_env, stats, seed=7)
    assert first == second and first["lengths"] == [50, 50]
    mujoco = run_episodes(model, make_env("mujoco", 2, max_episode_steps=50), stats, seed=7)
    assert mujoco["lengths"] == [50, 50] and np.isfinite(mujoco["mean_return"])
    if algo == "ppo":
        for out in ("rollout.html", "rollout.gif"):
            results = evaluate_policy(run_dir / POLICY_FILE, 1, seed=7, simulators=("mujoco",), max_episode_steps=5,
                                      render_to=tmp_path / out)
            assert list(results) == ["mujoco"] and (tmp_path / out).stat().st_size > 0
        assert "<html" in (tmp_path / "rollout.html").read_text()


def test_resuming_with_another_config_is_refused(tmp_path, demo_paths):
    cfg = tiny_config(tmp_path, demo_paths, 128)
    train(cfg)
    changed = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, learning_rate=1e-3))
    with pytest.raises(ConfigError, match="another config"):
        train(changed)


def test_missing_demos_is_a_config_error(tmp_path):
    cfg = tiny_config(tmp_path, [str(tmp_path / "none*.npz")], 128)
    with pytest.raises(ConfigError, match="matches no file"):
        train(cfg)


def test_the_study_report_judges_the_goal_from_the_mean_curves():
    from cheetah_jax.experiments import load_experiment

    study = load_experiment("warmstart")
    evaluations = [{"timesteps": s, "mean_return": r} for s, r in ((0, 10.0), (100, 50.0), (200, 90.0))]
    assert study.steps_to_reach(evaluations, 50.0) == 100 and study.steps_to_reach(evaluations, 91.0) is None
    scratch = {"final_return_mean": 100.0, "mean_curve_steps_to_scratch_final": 1000}
    fast_and_higher = {"final_return_mean": 120.0, "mean_curve_steps_to_scratch_final": 200}
    assert study.goal({"scratch": scratch, "warm": fast_and_higher}, budget=1000)["met"]
    slow = {**fast_and_higher, "mean_curve_steps_to_scratch_final": 400}
    lower = {**fast_and_higher, "final_return_mean": 90.0}
    never = {**fast_and_higher, "mean_curve_steps_to_scratch_final": None}
    for warm in (slow, lower, never):
        assert not study.goal({"scratch": scratch, "warm": warm}, budget=1000)["met"]
