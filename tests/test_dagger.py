"""DAgger (cheetah_jax/rl/dagger.py): the loop aggregates the learner's own states with the expert's labels, stops at
its goal or its round limit, resumes; the JAX port of the SB3 policy acts as SB3 does; bad input is named."""

from __future__ import annotations

import dataclasses
import json

import gymnasium as gym
import numpy as np
import pytest

from cheetah_jax.config import ConfigError
from cheetah_jax.rl.bc import BCConfig, Demos
from cheetah_jax.rl.dagger import DaggerOptions, Round, dagger_loop, demo_folder, recipe
from cheetah_jax.rl.jax_policy import jax_policy, policy_action


def _expert(s):
    return -0.5 * s  # the synthetic expert's label at state s


def _episode(gain: float, start: float, steps: int) -> np.ndarray:
    """States of s' = s + a under the linear policy a = gain s."""
    return start * (1.0 + gain) ** np.arange(steps)


def _demos(states: np.ndarray, actions: np.ndarray) -> Demos:
    ends = np.zeros(len(states), bool)
    ends[-1] = True
    column = states[:, None].astype(np.float32)
    return Demos(column, actions[:, None].astype(np.float32), np.zeros(len(states), np.float32), column, ends)


def _fit(data: Demos, previous=None) -> float:
    """Least-squares gain a = k s of the data's labels; the learner starts biased toward a worse gain."""
    s, a = data.obs[:, 0], data.actions[:, 0]
    return float((s @ a) / (s @ s)) + 0.3 / len(s)


def _error(gain: float, data: Demos) -> float:
    return float(np.mean((gain * data.obs[:, 0] - data.actions[:, 0]) ** 2))


def test_the_dagger_loop_aggregates_learner_states_with_expert_labels_and_resumes():
    demo_states = _episode(-0.5, 1.0, 5)
    data = _demos(demo_states, _expert(demo_states))
    visited = []

    def label(gain, iteration):
        states = _episode(gain, 2.0 + iteration, 4)  # the learner drives
        visited.append(states)
        return _demos(states, _expert(states)), 10 * len(states)

    def evaluate(gain):
        return [-abs(gain + 0.5) * 100, -abs(gain + 0.5) * 100], 7

    options = DaggerOptions(demo="d", iterations=3)
    saved = []
    rounds = dagger_loop(data, options, goal=0.0, fit=_fit, evaluate=evaluate, label=label, error=_error,
                         save=lambda d, r, p: saved.append((d, list(r))))
    assert len(rounds) == 4 and [r.labels for r in rounds] == [4, 4, 4, 0]  # the round limit, then a last clone
    final = saved[-1][0]
    assert len(final.rewards) == 5 + 3 * 4 == rounds[-1].data_steps
    learner_states = final.obs[5:, 0]
    np.testing.assert_allclose(learner_states, np.concatenate(visited), rtol=1e-6)  # the learner's own states ...
    np.testing.assert_allclose(final.actions[5:, 0], _expert(learner_states), rtol=1e-6)  # ... with expert labels
    assert final.ends.sum() == 1 + 3  # every labelled episode its own segment
    assert [r.label_sim_steps for r in rounds] == [40, 40, 40, 0] and all(r.eval_sim_steps == 7 for r in rounds)
    # the gains the rounds fitted approach the expert's as data accumulate
    gains = [_fit(saved[i][0]) for i in range(4)]
    assert abs(gains[-1] + 0.5) < abs(_fit(data) + 0.5)
    # each round measures its clone's error on its data and on the labels of its own states, before refitting
    assert rounds[0].train_mse == pytest.approx(_error(_fit(data), data))
    assert rounds[0].own_mse == pytest.approx(_error(_fit(data), Demos(*(a[5:9] for a in final))))
    assert rounds[-1].own_mse is None and rounds[-1].train_mse is not None
    assert [len(r.label_returns) for r in rounds] == [1, 1, 1, 0]  # one labelled episode a round, its return

    # resumed after its second round, the loop continues from the saved data and rounds, to the same end
    data_2, rounds_2 = saved[1]
    visited.clear()
    resumed = dagger_loop(data_2, options, goal=0.0, fit=_fit, evaluate=evaluate, label=label, error=_error,
                          rounds=[Round(**{k: getattr(r, k) for k in ("iteration", "data_steps", "returns", "labels")})
                                  for r in rounds_2])
    assert [r.iteration for r in resumed] == [0, 1, 2, 3] and resumed[-1].data_steps == rounds[-1].data_steps

    # a goal met stops at once, with no labels spent
    early = dagger_loop(data, options, goal=-1e9, fit=_fit, evaluate=evaluate, label=label, error=_error)
    assert len(early) == 1 and early[0].labels == 0


def test_a_warm_dagger_loop_hands_each_round_the_last_clone_and_a_resumed_one_its_saved_clone_a_cold_none():
    fits = []

    def fit(data, previous):
        fits.append(previous)
        return len(fits)  # the policy: which fit made it

    def label(policy, iteration):
        states = np.ones(3)
        return _demos(states, states), 0

    options = DaggerOptions(demo="d", iterations=2, warm=True)
    dagger_loop(_demos(np.ones(2), np.ones(2)), options, goal=1e9, fit=fit, evaluate=lambda p: ([0.0], 1),
                label=label, error=lambda p, d: 0.0)
    assert fits == [None, 1, 2]
    fits.clear()
    dagger_loop(_demos(np.ones(2), np.ones(2)), options, goal=1e9, fit=fit, evaluate=lambda p: ([0.0], 1),
                label=label, error=lambda p, d: 0.0, rounds=[Round(0, 2, [0.0], labels=3)], policy="saved")
    assert fits == ["saved", 1]
    fits.clear()
    dagger_loop(_demos(np.ones(2), np.ones(2)), dataclasses.replace(options, warm=False), goal=1e9, fit=fit,
                evaluate=lambda p: ([0.0], 1), label=label, error=lambda p, d: 0.0)
    assert fits == [None, None, None]  # without warm every round's clone is fresh (it once continued the last)


def test_with_several_fit_seeds_each_round_keeps_the_clone_best_on_the_selection_episodes():
    fitted, evaluated = [], []

    def fit(data, previous, seed=None):
        fitted.append((previous, seed))
        return seed  # the policy: which seed made it

    def label(policy, iteration):
        states = np.ones(3)
        return _demos(states, states), 0

    options = DaggerOptions(demo="d", iterations=1, fit_seeds=3, bc=BCConfig(seed=10))
    rounds = dagger_loop(_demos(np.ones(2), np.ones(2)), options, goal=1e9, fit=fit,
                         evaluate=lambda p: (evaluated.append(p) or [0.0], 1), label=label, error=lambda p, d: 0.0,
                         select=lambda p: {10: 1.0, 11: 3.0, 12: 2.0}[p])
    assert fitted == [(None, 10), (None, 11), (None, 12)] * 2  # fresh candidates, every round
    assert evaluated == [11, 11] and rounds[0].fit_selection == [1.0, 3.0, 2.0]
    with pytest.raises(ConfigError, match="dagger.fit_seeds = 2 picks among fresh clones"):
        DaggerOptions(demo="d", fit_seeds=2, warm=True).validate()
    with pytest.raises(ConfigError, match="picked on the episodes they are reported on"):
        DaggerOptions(demo="d", fit_seeds=2, select_seed=7, eval_seed=7).validate()


def test_the_expert_share_of_the_labelled_steps_decays_by_round_and_bad_options_are_named():
    assert [DaggerOptions(demo="d", beta=1.0, beta_decay=0.5).beta_of(i) for i in range(3)] == [1.0, 0.5, 0.25]
    assert DaggerOptions(demo="d", beta=0.3).beta_of(5) == 0.3  # no decay by default
    with pytest.raises(ConfigError, match="dagger.beta_decay = 0.0"):
        DaggerOptions(demo="d", beta_decay=0.0).validate()
    with pytest.raises(ConfigError, match="dagger.beta_decay = 1.5"):
        DaggerOptions(demo="d", beta_decay=1.5).validate()
    with pytest.raises(ConfigError, match="dagger.subfolder = 'a/b'"):
        DaggerOptions(demo="d", subfolder="a/b").validate()
    with pytest.raises(ConfigError, match="dagger.steps = 0"):
        DaggerOptions(demo="d", steps=0).validate()
    with pytest.raises(ConfigError, match="dagger.label_draws = 0"):
        DaggerOptions(demo="d", label_draws=0).validate()


def test_averaged_labels_are_the_mean_of_independent_draws_with_a_share_of_their_variance():
    import jax

    from cheetah_jax.brax_bridge.mpc import mean_of_draws

    def draw(key):  # a noisy label: one MPC re-plan stands for a draw of N(0.3, 1)
        return 0.3 + jax.random.normal(key, (2000,))

    key = jax.random.PRNGKey(0)
    mean = np.asarray(mean_of_draws(draw, key, 4))
    by_hand = np.mean([np.asarray(draw(k)) for k in jax.random.split(key, 4)], axis=0)
    np.testing.assert_allclose(mean, by_hand, rtol=1e-5, atol=1e-6)
    assert mean.mean() == pytest.approx(0.3, abs=0.05) and mean.var() == pytest.approx(1 / 4, rel=0.15)


def test_a_run_logged_before_an_option_existed_resumes_under_its_default_but_not_under_another_value():
    import dataclasses

    now = dataclasses.asdict(DaggerOptions(demo="d"))
    logged = {k: v for k, v in now.items() if k not in ("beta_decay", "warm", "subfolder", "label_draws")}
    assert recipe(logged) == recipe(now)
    assert recipe(logged) != recipe(dataclasses.asdict(DaggerOptions(demo="d", warm=True)))
    assert recipe(logged) != recipe(dataclasses.asdict(DaggerOptions(demo="d", label_draws=4)))
    logged_bc = {**now, "bc": {k: v for k, v in now["bc"].items() if k != "obs_noise"}}
    assert recipe(logged_bc) == recipe(now)
    noisy = DaggerOptions(demo="d", bc=dataclasses.replace(DaggerOptions().bc, obs_noise=0.1))
    assert recipe(logged_bc) != recipe(dataclasses.asdict(noisy))
    assert recipe(now) == recipe({**now, "iterations": 99, "target": 0.5})  # when to stop may change


def test_the_check_cuts_the_aggregated_data_at_a_round_and_averages_rewards_by_window():
    from cheetah_jax.rl.dagger_check import prefix, window_means

    data = _demos(np.arange(10.0), np.arange(10.0))
    first = prefix(data, 4)
    assert first.obs[:, 0].tolist() == [0, 1, 2, 3] and first.ends.tolist() == [False, False, False, True]
    rewards = np.array([[1.0, 1.0, 3.0, 3.0, 9.0], [3.0, 3.0, 5.0, 5.0, 9.0]])
    assert window_means(rewards, 2) == [2.0, 4.0]  # the incomplete last window is left out


class _Box(gym.Env):
    observation_space = gym.spaces.Box(-np.inf, np.inf, (17,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)

    def reset(self, *, seed=None, options=None):
        return np.zeros(17, np.float32), {}

    def step(self, action):
        return np.zeros(17, np.float32), 0.0, False, False, {}


def test_the_jax_port_of_the_policy_acts_as_sb3_predicts():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    stats = VecNormalize(DummyVecEnv([_Box]), clip_obs=3.0)
    rng = np.random.default_rng(0)
    stats.obs_rms.mean, stats.obs_rms.var = rng.normal(size=17), rng.uniform(0.5, 2.0, 17)
    model = PPO("MlpPolicy", stats, policy_kwargs=dict(net_arch=dict(pi=[32, 16], vf=[8])), seed=0, device="cpu")
    with __import__("torch").no_grad():
        model.policy.action_net.weight.normal_(0.0, 2.0)  # large actions, so the clip to [-1, 1] is exercised
    obs = rng.normal(scale=3.0, size=(64, 17)).astype(np.float32)
    expected, _ = model.predict(stats.normalize_obs(obs), deterministic=True)
    got = np.asarray(policy_action(jax_policy(model, stats), obs))
    assert np.mean(np.abs(got) == 1.0) > 0.1
    np.testing.assert_allclose(got, np.clip(expected, -1, 1), atol=1e-5)


def test_a_warm_clone_read_back_from_its_files_is_fitted_and_saved_again(tmp_path):
    """A resumed warm run continues the clone of its last_clone.zip + .pkl: the VecNormalize read back has no env,
    and saving it after the next fit must work (it once failed there, losing the round's labels)."""
    from cheetah_jax.rl import dagger, dagger_run
    from cheetah_jax.rl.evaluate import load_policy

    learner = dagger.load_learner(dagger.DaggerOptions(demo="x"), "halfcheetah")
    learner = dataclasses.replace(learner, run=dataclasses.replace(learner.run, num_envs=2, net_arch=(16, 16)))
    fit = dagger.make_fit(learner, BCConfig(epochs=1, holdout=0.0, critic=False), "halfcheetah", tmp_path / "tb")
    rng = np.random.default_rng(0)
    obs, ends = rng.standard_normal((40, 17)).astype(np.float32), np.arange(40) == 39
    data = Demos(obs, rng.uniform(-1, 1, (40, 6)).astype(np.float32), np.zeros(40, np.float32), obs, ends)
    write = lambda path, blob: path.write_bytes(blob)  # noqa: E731
    dagger_run.save_policy(tmp_path / "last_clone.zip", fit(data), write)
    again = fit(data, load_policy(tmp_path / "last_clone.zip"))
    dagger_run.save_policy(tmp_path / "last_clone.zip", again, write)
    assert load_policy(tmp_path / "last_clone.zip")[1].obs_rms.mean.shape == (17,)
    weights = lambda policy: jax_policy(*policy)["w"][0]  # noqa: E731
    more = Demos(*(np.concatenate([a] * 15) for a in data))  # 600 steps: the seed orders 3 batches
    np.testing.assert_array_equal(weights(fit(more, None, 5)), weights(fit(more, None, 5)))  # a seed is a fit
    assert not np.allclose(weights(fit(more, None, 5)), weights(fit(more)))


def test_a_fit_with_a_holdout_fits_the_rest_and_stops_on_it(tmp_path):
    """``bc.holdout`` keeps the last share of every segment out of the fit (the normaliser too) and measures it after
    every epoch; with ``bc.patience`` the fit stops on it. The history is the fit's ``history``."""
    from cheetah_jax.rl import dagger

    learner = dagger.load_learner(dagger.DaggerOptions(demo="x"), "halfcheetah")
    learner = dataclasses.replace(learner, run=dataclasses.replace(learner.run, num_envs=2, net_arch=(16, 16)))
    rng = np.random.default_rng(0)
    obs = rng.standard_normal((80, 17)).astype(np.float32)
    obs[np.arange(80) % 40 >= 30] += 100.0  # the held-out quarter of each segment lies far away
    data = Demos(obs, rng.uniform(-1, 1, (80, 6)).astype(np.float32), np.zeros(80, np.float32), obs,
                 np.arange(80) % 40 == 39)
    fit = dagger.make_fit(learner, BCConfig(epochs=60, holdout=0.25, patience=2, learning_rate=1e-2, critic=False),
                          "halfcheetah", tmp_path / "tb")
    assert fit.history == {}
    _, stats = fit(data)
    assert np.all(np.abs(stats.obs_rms.mean) < 1.0)  # the normaliser saw only the 60 fitted steps
    curve = fit.history["held_out_mse"]
    assert len(curve) == len(fit.history["actor_nll"]) == fit.history["best_epoch"] + 2 < 60


def test_bad_dagger_input_is_named(tmp_path):
    with pytest.raises(ConfigError, match="dagger.demo = 'gait': no .*demo.npz"):
        demo_folder(str(tmp_path), "gait", "halfcheetah_v5")
    (tmp_path / "gait").mkdir()
    (tmp_path / "gait" / "demo.npz").write_bytes(b"")
    (tmp_path / "gait" / "demo.json").write_text(json.dumps({"env": {"name": "halfcheetah"}, "tracker": {"kind": "mpc"}}))
    with pytest.raises(ConfigError, match="recorded in 'halfcheetah', but demos.env = 'halfcheetah_v5'"):
        demo_folder(str(tmp_path), "gait", "halfcheetah_v5")
    (tmp_path / "gait" / "demo.json").write_text(json.dumps({"env": {"name": "halfcheetah_v5"}, "tracker": {"kind": "pd"}}))
    with pytest.raises(ConfigError, match="'pd' tracker"):
        demo_folder(str(tmp_path), "gait", "halfcheetah_v5")
    with pytest.raises(ConfigError, match="dagger.beta"):
        DaggerOptions(demo="gait", beta=2.0).validate()
    with pytest.raises(ConfigError, match="dagger.data_from = 'a/b'"):
        DaggerOptions(demo="gait", data_from="a/b").validate()
    with pytest.raises(ConfigError, match="the run's own subfolder"):
        DaggerOptions(demo="gait", data_from="run", subfolder="run").validate()
    with pytest.raises(ConfigError, match="bc.obs_noise = -0.1"):
        BCConfig(obs_noise=-0.1).validate()


def test_a_run_may_start_from_another_runs_aggregated_data(tmp_path):
    from cheetah_jax.rl.dagger import initial_data

    assert initial_data(tmp_path, DaggerOptions(demo="gait")) == tmp_path / "demo.npz"
    options = DaggerOptions(demo="gait", subfolder="new", data_from="old")
    with pytest.raises(ConfigError, match="dagger.data_from = 'old': .*old/dagger.npz does not exist"):
        initial_data(tmp_path, options)
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "dagger.npz").write_bytes(b"")
    assert initial_data(tmp_path, options) == tmp_path / "old" / "dagger.npz"


def test_critic_warmup_sac_keeps_the_actor_and_entropy_weight_until_its_step_then_learns_jointly():
    """Condition ``warmup`` (cheetah_jax/rl/demo_rl.py): only the critics move while the actor is frozen."""
    import torch as th

    from cheetah_jax.rl.demo_rl import CriticWarmupSAC

    model = CriticWarmupSAC("MlpPolicy", "Pendulum-v1", learning_starts=0, batch_size=32, seed=0, device="cpu",
                            policy_kwargs=dict(net_arch=[16]))
    model.actor_frozen_until = 60

    def flat(module):
        return th.cat([p.detach().flatten().clone() for p in module.parameters()])

    actor, critic, alpha = flat(model.actor), flat(model.critic), model.log_ent_coef.detach().clone()
    model.learn(60)
    assert th.equal(flat(model.actor), actor) and th.equal(model.log_ent_coef.detach(), alpha)
    assert not th.equal(flat(model.critic), critic)
    model.learn(20, reset_num_timesteps=False)
    assert not th.equal(flat(model.actor), actor) and not th.equal(model.log_ent_coef.detach(), alpha)


def test_value_warmup_ppo_trains_the_value_net_alone_until_its_step_then_learns_jointly(tmp_path):
    """Condition ``warmup`` for PPO (cheetah_jax/rl/demo_rl.py): only the value net moves while the actor is frozen."""
    import torch as th

    from cheetah_jax.rl.demo_rl import CriticWarmupPPO

    model = CriticWarmupPPO("MlpPolicy", "Pendulum-v1", n_steps=32, batch_size=16, n_epochs=2, seed=0, device="cpu",
                            policy_kwargs=dict(net_arch=dict(pi=[16], vf=[16])))
    model.actor_frozen_until = 64
    policy = model.policy

    def flat(*modules):
        return th.cat([p.detach().flatten().clone() for m in modules for p in m.parameters()])

    def actor_now():
        return th.cat([flat(policy.mlp_extractor.policy_net, policy.action_net), policy.log_std.detach().clone()])

    actor, value = actor_now(), flat(policy.mlp_extractor.value_net, policy.value_net)
    model.learn(64)
    assert th.equal(actor_now(), actor)
    assert not th.equal(flat(policy.mlp_extractor.value_net, policy.value_net), value)
    assert all(p.requires_grad for p in policy.parameters())  # unfrozen for what follows
    model.save(tmp_path / "model.zip")
    assert CriticWarmupPPO.load(tmp_path / "model.zip").actor_frozen_until == 64  # a resumed run keeps its warm-up
    model.learn(32, reset_num_timesteps=False)
    assert not th.equal(actor_now(), actor)


@pytest.mark.slow  # rolls the committed PPO policy out in the stock env (compiles it)
def test_the_expert_of_a_policy_demonstration_labels_against_the_policys_whole_rollout(tmp_path):
    """A demonstration that tracked a policy's rollout (no plan file) gets that rollout as the expert's reference:
    every recorded step and the MPC's look-ahead, starting one step after the policy's reset."""
    from pathlib import Path

    import jax

    from cheetah_jax.brax_bridge import demos, tracking
    from cheetah_jax.brax_bridge.demos import expert_targets
    from cheetah_jax.rl.evaluate import load_policy

    policy = Path(__file__).parents[1] / "results" / "warmstart" / "20261215T120015Z" / "best_ppo_scratch.zip"
    path = tmp_path / "demos.toml"
    path.write_text(f'[demos]\noutput = "{tmp_path}"\nsteps = 12\nepisodes = 1\ntune = false\nstart = "reference"\n'
                    f'tracker = "mpc"\n[mpc]\nhorizon = 3\nsamples = 3\n[[plan]]\nname = "rl"\npolicy = "{policy}"\n')
    cfg = demos.load_demos_config(path)
    tgt = expert_targets(cfg, 0)
    assert tgt.qpos.shape == (12 + cfg.mpc.horizon_pad, 9)
    env = tracking.make_env("halfcheetah")
    start = env.reset(jax.random.PRNGKey(cfg.demos.seed))
    first = tracking.make_policy_rollout(env, policy_action, 1)(jax_policy(*load_policy(str(policy))), start)
    np.testing.assert_allclose(tgt.qpos[0], np.asarray(first.qpos[1]), atol=1e-5)
