"""Warm-start RL: discounted returns, behaviour cloning, the DAPG term and RLPD's demonstration batches and critic
pre-training, the imitation reward, tiny resumable training runs (bit-exact for the new conditions), deterministic
evaluation."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import torch as th
import pytest
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecNormalize

from cheetah_jax.config import ConfigError, apply_overrides, load_section
from cheetah_jax.rl import bc, demo_rl, imitation
from cheetah_jax.rl.evaluate import evaluate_policy, load_policy, make_env, run_episodes
from cheetah_jax.rl.train import POLICY_FILE, PROGRESS_FILE, STATS_FILE, RunConfig, TrainConfig, WarmStartConfig, train
from cheetah_jax.rl.vecenv import BraxVecEnv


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


def test_input_noise_makes_the_clone_flatter_around_its_data_and_is_seeded(venv, demo_paths):
    """Noise on the inputs penalises the actor's slope in them (Bishop 1995): the clone's action moves less when its
    normalised input does."""
    demos = bc.load_demos(demo_paths)

    def fit(noise: float):
        env = VecNormalize(venv)
        model = PPO("MlpPolicy", env, seed=0, device="cpu", policy_kwargs=dict(net_arch=[64, 64]))
        cfg = bc.BCConfig(epochs=20, batch_size=64, critic=False, obs_noise=noise)
        bc.init_normalization(env, demos, cfg.var_floor)
        bc.clone_ppo(model, env, demos, cfg)
        z = th.as_tensor(env.normalize_obs(demos.obs), dtype=th.float32).requires_grad_(True)
        actions = model.policy.get_distribution(z).distribution.mean
        (slope,) = th.autograd.grad(actions.pow(2).sum(), z)  # d|a|^2/dz summed over the data: a scale of the slope
        return actions.detach().numpy(), float(slope.norm())

    plain, noisy, again = fit(0.0), fit(1.0), fit(1.0)
    np.testing.assert_array_equal(noisy[0], again[0])
    assert noisy[1] < 0.7 * plain[1], (plain[1], noisy[1])


@pytest.mark.parametrize("algorithm", [PPO, SAC])
def test_early_stopping_keeps_the_best_held_out_epoch(venv, demo_paths, algorithm):
    """Held-out labels unrelated to the training labels: the held-out error is best early, so the fit stops
    ``patience`` epochs after its best epoch and hands back that epoch's weights."""
    demos = bc.load_demos(demo_paths)
    rng = np.random.default_rng(1)
    noise = lambda d: d._replace(actions=rng.uniform(-1, 1, d.actions.shape).astype(np.float32))  # noqa: E731
    train_part, held_out = (noise(d) for d in bc.split_holdout(demos, 0.3))
    env = VecNormalize(venv)
    model = algorithm("MlpPolicy", env, seed=0, device="cpu", policy_kwargs=dict(net_arch=[64, 64]))
    cfg = bc.BCConfig(epochs=200, batch_size=32, learning_rate=3e-3, holdout=0.3, patience=3, critic=False)
    bc.init_normalization(env, train_part, cfg.var_floor)
    clone = bc.clone_ppo if algorithm is PPO else bc.clone_sac
    history = clone(model, env, train_part, cfg, held_out)
    curve = history["held_out_mse"]
    assert len(curve) < cfg.epochs and len(curve) == history["best_epoch"] + cfg.patience
    assert history["best_epoch"] == int(np.argmin(curve)) + 1
    np.testing.assert_allclose(bc.action_error(model, env, held_out), min(curve), rtol=1e-5)


@pytest.mark.parametrize("schedule", bc.LR_SCHEDULES)
def test_the_step_size_follows_the_schedule(schedule):
    layer = th.nn.Linear(2, 1)
    optimizer = th.optim.Adam(layer.parameters(), lr=0.1)
    steps = []

    def epoch() -> dict[str, float]:
        steps.append(optimizer.param_groups[0]["lr"])
        optimizer.step()
        return {"loss": 0.0}

    history = bc._fit_epochs(bc.BCConfig(epochs=10, lr_schedule=schedule), optimizer, epoch, layer, None)
    assert len(steps) == 10 and history == {"loss": [0.0] * 10}
    if schedule == "constant":
        assert steps == [0.1] * 10
    else:
        assert steps[0] == 0.1 and all(np.diff(steps) < 0) and steps[-1] < 0.003


@pytest.mark.parametrize("change, message", [
    ({"patience": 5, "holdout": 0.0}, "bc.patience = 5 stops on held-out steps, but bc.holdout = 0"),
    ({"patience": -1}, "bc.patience = -1"),
    ({"holdout": 1.0}, "bc.holdout = 1.0"),
    ({"lr_schedule": "linear"}, "bc.lr_schedule = 'linear': one of constant, cosine"),
])
def test_bad_cloning_options_are_named(change, message):
    with pytest.raises(ConfigError, match=message):
        bc.BCConfig(**change).validate()


def test_sac_replay_buffer_is_prefilled_with_demo_transitions(venv, demo_paths):
    model = SAC("MlpPolicy", VecNormalize(venv), seed=0, device="cpu", buffer_size=1000,
                policy_kwargs=dict(net_arch=[32]))
    demos = bc.load_demos(demo_paths)
    assert bc.add_transitions(model.replay_buffer, demos) == 600
    assert model.replay_buffer.size() == 300  # per env slot
    np.testing.assert_allclose(model.replay_buffer.observations[:300].reshape(600, 17), demos.obs)


def _demo_nll(model, env, demos) -> float:
    """Mean negative log-likelihood of all demonstration actions under the policy (a deterministic measurement)."""

    with th.no_grad():
        dist = model.policy.get_distribution(th.as_tensor(env.normalize_obs(demos.obs)))
        return float(-dist.log_prob(th.as_tensor(demos.actions)).mean())


def test_the_dapg_term_decays_changes_the_update_and_vanishes_at_lambda0_zero(venv, demo_paths):

    env = VecNormalize(venv)
    model = demo_rl.DAPG("MlpPolicy", env, seed=0, device="cpu", n_steps=32, batch_size=16, n_epochs=2,
                         policy_kwargs=dict(net_arch=[32, 32]))
    demos = bc.load_demos(demo_paths)
    model.demo_term = demo_rl.DemoTerm.create(demos, demo_rl.DAPGConfig(lambda0=0.0), seed=0)
    model.learn(64)  # a filled rollout buffer and a logger; one update at lambda0 = 0
    start = (copy.deepcopy(model.policy.state_dict()), copy.deepcopy(model.policy.optimizer.state_dict()),
             np.random.get_state())

    def update(train, lambda0=1.0, lambda1=0.95):
        policy, optimizer, numpy_rng = start
        model.policy.load_state_dict(policy)
        model.policy.optimizer.load_state_dict(copy.deepcopy(optimizer))  # Adam would update a loaded state in place
        np.random.set_state(numpy_rng)  # the rollout buffer's minibatch order
        model.demo_term = demo_rl.DemoTerm.create(demos, demo_rl.DAPGConfig(lambda0, lambda1, 8), seed=1)
        train()
        return [p.detach().clone() for p in model.policy.parameters()], _demo_nll(model, env, demos)

    plain, plain_nll = update(lambda: PPO.train(model))
    zero, _ = update(model.train, lambda0=0.0)
    assert all(th.equal(a, b) for a, b in zip(plain, zero))  # lambda0 = 0: exactly PPO's update
    with_bc, with_bc_nll = update(model.train)
    assert not all(th.equal(a, b) for a, b in zip(plain, with_bc))
    assert with_bc_nll < plain_nll, (plain_nll, with_bc_nll)  # the term pulls towards the demonstrations

    model.demo_term = demo_rl.DemoTerm.create(demos, demo_rl.DAPGConfig(2.0, 0.5, 8), seed=1)
    terms = []
    model.demo_nll = lambda: terms.append(model.demo_term.weight) or demo_rl.DAPG.demo_nll(model)
    for _ in range(3):
        model.train()
    del model.demo_nll
    minibatches = 2 * (64 // 16)  # n_epochs x rollout / batch_size: one term per PPO minibatch
    assert terms == [2.0] * minibatches + [1.0] * minibatches + [0.5] * minibatches
    assert model.demo_term.updates == 3 and model.logger.name_to_value["train/bc_weight"] == 0.5


def _rlpd_model(venv, demo_paths, demo_ratio, **kwargs):
    model = SAC("MlpPolicy", VecNormalize(venv, norm_reward=False), seed=0, device="cpu", buffer_size=200,
                batch_size=64, policy_kwargs=dict(net_arch=[32, 32]), replay_buffer_class=demo_rl.DemoMixReplayBuffer,
                replay_buffer_kwargs=dict(demo_ratio=demo_ratio), **kwargs)
    model.set_logger(configure(None, []))
    assert model.replay_buffer.set_demonstrations(bc.load_demos(demo_paths)) == 600
    return model


def test_every_rlpd_batch_holds_the_configured_demo_share(venv, demo_paths):
    model = _rlpd_model(venv, demo_paths, demo_ratio=0.25)
    online = np.full((2, 17), 5.0, dtype=np.float32)
    for _ in range(50):  # online transitions: reward -10, demonstrations' rewards are about +1
        model.replay_buffer.add(online, online, np.zeros((2, 6)), np.full(2, -10.0), np.zeros(2), [{}, {}])
    assert model.replay_buffer.size() == 50 and model.replay_buffer.demos.size() == 600  # kept apart
    batches = []
    sample = model.replay_buffer.sample
    model.replay_buffer.sample = lambda n, env=None: batches.append(sample(n, env)) or batches[-1]
    model.train(gradient_steps=3, batch_size=64)  # SAC's own update draws its batches from the mixed buffer
    assert len(batches) == 3
    for batch in batches:
        rewards = batch.rewards.flatten().numpy()
        assert len(rewards) == 64 and (rewards[:16] > 0).all() and (rewards[16:] == -10.0).all()
    demos = bc.load_demos(demo_paths)  # demonstrations come normalised like the online data
    normalised = model.get_vec_normalize_env().normalize_obs(demos.obs)
    assert all(np.isclose(normalised, row, atol=1e-6).all(axis=1).any() for row in batches[0].observations[:16].numpy())


def test_the_demo_share_decays_linearly_with_the_online_transitions_to_zero(venv, demo_paths):
    model = _rlpd_model(venv, demo_paths, demo_ratio=0.5)
    buffer = model.replay_buffer = demo_rl.DemoMixReplayBuffer(200, venv.observation_space, venv.action_space,
                                                               n_envs=2, demo_ratio=0.5, demo_decay_steps=100)
    buffer.set_demonstrations(bc.load_demos(demo_paths))
    online = np.full((2, 17), 5.0, dtype=np.float32)
    shares = []
    for _ in range(3):
        for _ in range(25):  # 50 online transitions (2 envs), reward -10
            buffer.add(online, online, np.zeros((2, 6)), np.full(2, -10.0), np.zeros(2), [{}, {}])
        rewards = buffer.sample(64, model.get_vec_normalize_env()).rewards.flatten().numpy()
        assert len(rewards) == 64
        shares.append((buffer.demo_share, int((rewards != -10.0).sum())))
    assert shares == [(0.25, 16), (0.0, 0), (0.0, 0)]  # after 50, 100 and 150 of the 100 decay steps


def test_critic_pretraining_lowers_the_td_error_on_the_demos_and_leaves_the_actor(venv, demo_paths):
    """A short horizon (gamma 0.5) and a small entropy weight, so 300 steps reach the TD fixed point and the
    sampled targets' noise stays small: the TD loss then falls from about r^2 to the fitting error."""

    model = _rlpd_model(venv, demo_paths, demo_ratio=0.5, gamma=0.5, ent_coef=0.01)
    actor = copy.deepcopy(model.actor.state_dict())
    info = demo_rl.pretrain_critic(model, demo_rl.RLPDConfig(critic_steps=300))
    assert info["after"]["td_loss"] < 0.2 * info["before"]["td_loss"], info
    assert info["after"]["q_mean"] == pytest.approx(1.0 / (1 - 0.5), rel=0.2)  # rewards about 1
    assert all(th.equal(actor[k], v) for k, v in model.actor.state_dict().items())


PLAN_FILE = Path(__file__).parent / "data" / "periodic_v1.2_plan.json"  # a periodic plan of the stock Brax cheetah


def test_the_pose_term_pays_one_on_the_reference_and_its_weight_vanishes():
    cfg = imitation.ImitateConfig(plan=str(PLAN_FILE), weight=0.5, decay_steps=8)
    poses = imitation.reference_poses(cfg.plan, "halfcheetah")
    assert poses.shape == (12, imitation.POSE_SIZE)  # one cycle of the plan (0.6 s) at dt = 0.05 s
    on_reference = np.pad(poses[[3, 7]], ((0, 0), (0, 9)))
    off_reference = on_reference + np.r_[np.zeros(2), 0.3 * np.ones(6), np.zeros(9)]
    assert imitation.pose_reward(on_reference, poses, cfg.coordinate_weights) == pytest.approx([1.0, 1.0])
    assert np.all(imitation.pose_reward(off_reference, poses, cfg.coordinate_weights) < 0.6)
    assert [cfg.weight_at(t) for t in (0, 4, 8, 100)] == [0.5, 0.25, 0.0, 0.0]

    shaped = imitation.ImitationReward(BraxVecEnv(2, seed=3, max_episode_steps=50), poses, cfg)
    plain = BraxVecEnv(2, seed=3, max_episode_steps=50)
    shaped.reset(), plain.reset()
    actions = np.full((2, 6), 0.3, np.float32)
    extra = []
    for _ in range(6):  # 2 envs: the weight is 0.5, 0.375, 0.25, 0.125, 0, 0
        obs, shaped_reward, _, _ = shaped.step(actions)
        _, task_reward, _, _ = plain.step(actions)
        extra.append(shaped_reward - task_reward)
        expected = shaped.last_weight * imitation.pose_reward(obs, poses, cfg.coordinate_weights)
        np.testing.assert_allclose(extra[-1], expected, atol=1e-5)
    assert np.all(np.asarray(extra[:4]) > 0) and np.all(np.asarray(extra[4:]) == 0)


def test_imitate_needs_an_existing_periodic_plan(tmp_path):
    with pytest.raises(ConfigError, match="needs warmstart.imitate.plan"):
        load_section(TrainConfig, apply_overrides({}, ["warmstart.condition='imitate'"]), "config")
    with pytest.raises(ConfigError, match="does not exist"):
        imitation.reference_poses(str(tmp_path / "none.json"), "halfcheetah")


def tiny_config(tmp_path, demo_paths, total, algo="ppo", condition="clone"):
    return TrainConfig(
        run=RunConfig(name=f"tiny_{algo}", algo=algo, total_timesteps=total, num_envs=2, max_episode_steps=50,
                      out_dir=str(tmp_path), eval_every=128, eval_episodes=2, checkpoint_every=128,
                      net_arch=(32, 32)),
        ppo=dataclasses.replace(TrainConfig().ppo, n_steps=64, batch_size=64, n_epochs=2),
        sac=dataclasses.replace(TrainConfig().sac, buffer_size=2000, learning_starts=64, batch_size=32,
                                gradient_steps=1),
        warmstart=WarmStartConfig(condition=condition, demos=tuple(demo_paths), bc=bc.BCConfig(epochs=2),
                                  imitate=imitation.ImitateConfig(plan=str(PLAN_FILE), decay_steps=300)),
    )


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_tiny_warm_run_trains_saves_resumes_and_evaluates_deterministically(tmp_path, demo_paths, algo):
    cfg = tiny_config(tmp_path, demo_paths, 256, algo)
    progress = train(cfg)
    run_dir = cfg.run_dir
    assert run_dir.name == f"tiny_{algo}_clone_s0"
    for name in (POLICY_FILE, STATS_FILE, PROGRESS_FILE):
        assert (run_dir / name).is_file()
    saved = json.loads((run_dir / PROGRESS_FILE).read_text())
    assert saved["timesteps"] >= 256 and saved["warm_start"]["held_out_steps"] == 120
    assert progress["timesteps"] == saved["timesteps"]  # the study's final evaluation reads it from the return
    assert [e["timesteps"] for e in progress["evaluations"]][:3] == [0, 128, 256]

    resumed = train(dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, total_timesteps=512)))
    assert resumed["evaluations"][:3] == progress["evaluations"][:3]
    assert json.loads((run_dir / PROGRESS_FILE).read_text())["timesteps"] >= 512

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


def test_frozen_observation_statistics_stay_those_the_clone_was_fit_with(tmp_path, demo_paths):
    """``warmstart.freeze_obs_stats``: the published normaliser still holds the clone's statistics after training
    (and the statistics of a run without it have moved); a condition without a clone refuses it."""
    stats_after = {}
    for freeze, until in ((True, 0), (False, 0), (True, 64)):
        cfg = tiny_config(tmp_path / f"{freeze}{until}", demo_paths, 256, "ppo", "clone")
        cfg = dataclasses.replace(cfg, warmstart=dataclasses.replace(cfg.warmstart, freeze_obs_stats=freeze,
                                                                     freeze_obs_stats_until=until))
        progress = train(cfg)
        _, stats_after[freeze, until] = load_policy(cfg.run_dir / POLICY_FILE)
    demos = bc.split_holdout(bc.load_demos(demo_paths), cfg.warmstart.bc.holdout)[0]
    fitted = VecNormalize(BraxVecEnv(2, seed=0, max_episode_steps=50))
    bc.init_normalization(fitted, demos, cfg.warmstart.bc.var_floor)
    frozen, moving, thawed = (stats_after[key].obs_rms for key in ((True, 0), (False, 0), (True, 64)))
    assert isinstance(frozen, bc.FrozenRunningMeanStd) and frozen.count == fitted.obs_rms.count
    np.testing.assert_array_equal(frozen.mean, fitted.obs_rms.mean)
    np.testing.assert_array_equal(frozen.var, fitted.obs_rms.var)
    assert moving.count > fitted.obs_rms.count and not np.array_equal(moving.mean, fitted.obs_rms.mean)
    # frozen to step 64: they move again from the rollout at step 128, so they took in the second rollout only
    assert not isinstance(thawed, bc.FrozenRunningMeanStd) and fitted.obs_rms.count < thawed.count < moving.count
    assert progress["timesteps"] >= 256
    with pytest.raises(ConfigError, match="freeze_obs_stats"):
        WarmStartConfig(condition="scratch", freeze_obs_stats=True).validate()
    with pytest.raises(ConfigError, match="freeze_obs_stats_until"):
        WarmStartConfig(condition="clone", freeze_obs_stats_until=1000).validate()


def _evaluations(progress: dict) -> list[tuple]:
    return [(e["timesteps"], e["mean_return"], e["std_return"], e["mean_forward_speed"])
            for e in progress["evaluations"]]


@pytest.mark.parametrize("algo, condition", [("ppo", "dapg"), ("sac", "rlpd"), ("ppo", "imitate"),
                                             ("sac", "rlpd_paper"), ("ppo", "warmup")])
def test_a_stopped_and_resumed_run_of_the_new_conditions_equals_the_uninterrupted_run(tmp_path, demo_paths, algo,
                                                                                     condition):
    """The checkpoint holds dapg's term (update count, sampler) and rlpd's demonstration buffer (with rlpd_paper's
    decaying share), and imitate's weight follows the step count: resuming reproduces the uninterrupted run's
    evaluations exactly (PPO's value warm-up, to step 400, resumes as CriticWarmupPPO, its observation statistics
    frozen)."""
    cfg = tiny_config(tmp_path / "reference", demo_paths, 384, algo, condition)
    cfg = dataclasses.replace(cfg, warmstart=dataclasses.replace(
        cfg.warmstart, dapg=demo_rl.DAPGConfig(lambda0=1.0, lambda1=0.9, batch_size=32),
        rlpd=demo_rl.RLPDConfig(critic_steps=20),
        rlpd_paper=demo_rl.RLPDPaperConfig(gradient_steps=2, demo_decay_steps=256),
        warmup=demo_rl.WarmupConfig(steps=400), freeze_obs_stats=condition == "warmup"))
    reference_progress = train(cfg)
    reference = _evaluations(reference_progress)
    assert [row[0] for row in reference] == [0, 128, 256, 384]
    stopped = dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, out_dir=str(tmp_path / "stopped")))
    train(dataclasses.replace(stopped, run=dataclasses.replace(stopped.run, total_timesteps=256)))
    assert _evaluations(train(stopped)) == reference
    model, _ = load_policy(stopped.run_dir / POLICY_FILE)  # the published policy loads without the demonstrations
    assert type(model) is (PPO if algo == "ppo" else SAC)
    if condition == "rlpd_paper":  # no clone, LayerNorm critics, its own update ratio, demonstrations in the buffer
        norms = [m for m in model.critic.qf0 if isinstance(m, th.nn.LayerNorm)]
        assert len(norms) == 2 and model.gradient_steps == cfg.warmstart.rlpd_paper.gradient_steps
        assert "held_out_action_mse_after" not in reference_progress["warm_start"]
        assert reference_progress["warm_start"]["demo_buffer"] == 600
        # the share decays over 256 steps and is logged; an evaluation comes before its step's 2 transitions are added
        shares = [e["demo_share"] for e in reference_progress["evaluations"]]
        assert shares == pytest.approx([0.5, 0.5 * (1 - 126 / 256), 0.5 * (1 - 254 / 256), 0.0])


def test_the_sac_actor_cloning_term_fades_after_the_warm_up_and_resumes_exactly(tmp_path, demo_paths):
    term = demo_rl.ActorCloningTerm.create(bc.load_demos(demo_paths),
                                           demo_rl.WarmupConfig(steps=100, actor_bc=0.4, actor_bc_decay_steps=200), 0)
    assert [term.weight(t) for t in (100, 200, 300, 400)] == pytest.approx([0.4, 0.2, 0.0, 0.0])
    assert demo_rl.ActorCloningTerm(term.obs, term.actions, demo_rl.WarmupConfig(actor_bc=0.4), term.rng).weight(
        10**6) == 0.4  # no decay: held
    cfg = tiny_config(tmp_path / "reference", demo_paths, 384, "sac", "warmup")
    cfg = dataclasses.replace(cfg, warmstart=dataclasses.replace(cfg.warmstart, warmup=demo_rl.WarmupConfig(
        steps=128, actor_bc=0.4, actor_bc_decay_steps=512)))
    reference = _evaluations(train(cfg))
    stopped = dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, out_dir=str(tmp_path / "stopped")))
    train(dataclasses.replace(stopped, run=dataclasses.replace(stopped.run, total_timesteps=256)))
    assert _evaluations(train(stopped)) == reference  # the term's sampler travels in the checkpoint
    without = dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, out_dir=str(tmp_path / "without")),
                                  warmstart=dataclasses.replace(cfg.warmstart, warmup=demo_rl.WarmupConfig(steps=128)))
    unregularised = _evaluations(train(without))
    assert unregularised[:2] == reference[:2] and unregularised != reference  # the same until the term acts
    with pytest.raises(ConfigError, match="actor_bc belongs to SAC's condition warmup, not to run.algo = 'ppo'"):
        dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, algo="ppo")).validate()


def test_the_q_filter_keeps_the_cloning_term_only_where_the_critics_prefer_the_label(tmp_path, demo_paths):
    from cheetah_jax.rl.train import make_model

    cfg = tiny_config(tmp_path, demo_paths, 128, "sac", "warmup")
    env = VecNormalize(BraxVecEnv(2, seed=0, max_episode_steps=50))
    demos = bc.load_demos(demo_paths)
    bc.init_normalization(env, demos, 1e-2)
    model = make_model(cfg, env, tmp_path / "tb")
    losses = {}
    for q_filter in (False, True):
        warmup = demo_rl.WarmupConfig(actor_bc=0.4, actor_bc_q_filter=q_filter)
        model.actor_term = demo_rl.ActorCloningTerm.create(demos, warmup, seed=3)  # the same batch both times
        model.actor_bc_kept = ()
        losses[q_filter] = model.actor_cloning_loss()[1], model.actor_bc_kept[-1]
    obs, actions = demo_rl.ActorCloningTerm.create(demos, demo_rl.WarmupConfig(), seed=3).sample()
    z = th.as_tensor(env.normalize_obs(obs), dtype=th.float32)
    labels = th.as_tensor(model.policy.scale_action(actions), dtype=th.float32)
    with th.no_grad():
        policy_actions = model.actor(z, deterministic=True)
        q_labels, q_policy = (th.cat(model.critic(z, a), 1).min(1).values for a in (labels, policy_actions))
        prefer = q_labels > q_policy
        errors = ((policy_actions - labels) ** 2).sum(-1)
    assert losses[False] == (pytest.approx(errors.mean().item(), rel=1e-5), 1.0)
    assert 0.0 < prefer.float().mean().item() < 1.0  # an untrained critic prefers some labels, not all
    assert losses[True] == (pytest.approx((errors * prefer).mean().item(), rel=1e-5),
                            pytest.approx(prefer.float().mean().item()))


def test_behaviour_noise_widens_the_frozen_clones_actions_and_resumes_exactly(tmp_path, demo_paths):
    cfg = tiny_config(tmp_path / "reference", demo_paths, 384, "sac", "warmup")
    cfg = dataclasses.replace(cfg, warmstart=dataclasses.replace(cfg.warmstart, freeze_obs_stats=True,
                                                                 warmup=demo_rl.WarmupConfig(steps=256,
                                                                                             behaviour_noise=0.5)))
    reference = _evaluations(train(cfg))
    stopped = dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, out_dir=str(tmp_path / "stopped")))
    train(dataclasses.replace(stopped, run=dataclasses.replace(stopped.run, total_timesteps=128)))
    assert _evaluations(train(stopped)) == reference  # the noise draws come from the checkpointed generator
    quiet = dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, out_dir=str(tmp_path / "quiet")),
                                warmstart=dataclasses.replace(cfg.warmstart, warmup=demo_rl.WarmupConfig(steps=256)))
    unperturbed = _evaluations(train(quiet))
    assert unperturbed[:3] == reference[:3] and unperturbed[3] != reference[3]  # frozen alike; other data after
    with pytest.raises(ConfigError, match="behaviour_noise belongs to SAC's condition warmup"):
        dataclasses.replace(cfg, warmstart=dataclasses.replace(cfg.warmstart, condition="clone")).validate()


def test_layer_norm_critics_serve_any_sac_condition(tmp_path, demo_paths):
    cfg = tiny_config(tmp_path, demo_paths, 128, "sac", "warmup")
    cfg = dataclasses.replace(cfg, warmstart=dataclasses.replace(cfg.warmstart, critic_layer_norm=True))
    train(cfg)
    model, _ = load_policy(cfg.run_dir / POLICY_FILE)
    assert len([m for m in model.critic.qf0 if isinstance(m, th.nn.LayerNorm)]) == 2
    assert not any(isinstance(m, th.nn.LayerNorm) for m in model.actor.modules())


def test_a_config_saved_before_the_conditions_reads_as_clone_or_scratch(tmp_path, demo_paths):
    from cheetah_jax.config import config_to_dict
    from cheetah_jax.rl.train import _without_budget
    for condition, enabled in (("clone", True), ("scratch", False)):
        current = config_to_dict(tiny_config(tmp_path, demo_paths, 128, condition=condition))
        old_keys = {k: v for k, v in current["warmstart"].items() if k not in ("condition", "dapg", "rlpd")}
        old = {**current, "warmstart": {**old_keys, "enabled": enabled},
               "sac": {k: v for k, v in current["sac"].items() if k != "ent_coef"}}
        assert _without_budget(old) == _without_budget(current)


def test_conditions_must_fit_the_algorithm(tmp_path):
    from cheetah_jax.config import apply_overrides, load_section
    with pytest.raises(ConfigError, match="'dapg' does not apply to run.algo = 'sac'.*'rlpd'"):
        load_section(TrainConfig, apply_overrides({}, ["run.algo='sac'", "warmstart.condition='dapg'"]), "config")
    with pytest.raises(ConfigError, match="critic_layer_norm applies to SAC's critics, not to run.algo = 'ppo'"):
        load_section(TrainConfig, apply_overrides({}, ["run.algo='ppo'", "warmstart.critic_layer_norm=true"]), "config")
    with pytest.raises(ConfigError, match="unknown key 'warmstart.enabled'"):
        load_section(TrainConfig, {"warmstart": {"enabled": True}}, "config")


def test_resuming_with_another_config_is_refused(tmp_path, demo_paths):
    cfg = tiny_config(tmp_path, demo_paths, 128)
    train(cfg)
    changed = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, learning_rate=1e-3))
    with pytest.raises(ConfigError, match="another config"):
        train(changed)


def test_progress_without_its_checkpoint_is_a_config_error_that_says_how_to_rerun(tmp_path, demo_paths):
    cfg = tiny_config(tmp_path, demo_paths, 128)
    cfg.run_dir.mkdir(parents=True)
    (cfg.run_dir / "progress.json").write_text("{}")  # as a fresh clone has it: checkpoints are not in git
    with pytest.raises(ConfigError, match="no checkpoint .* delete .* to rerun it from step 0"):
        train(cfg)


def _dagger_run(folder: Path, demo_paths, net_arch=(32, 32)) -> Path:
    """A DAgger run's folder as `cheetah-jax demos --dagger` leaves it: a cloned PPO policy with its VecNormalize, and
    the aggregated data (here the demonstrations themselves, as labels)."""
    from cheetah_jax.rl import dagger_run

    folder.mkdir(parents=True)
    env = VecNormalize(BraxVecEnv(2, seed=0, max_episode_steps=50))
    clone = PPO("MlpPolicy", env, seed=1, device="cpu", policy_kwargs=dict(net_arch=list(net_arch)))
    data = bc.load_demos(demo_paths)
    bc.init_normalization(env, data, 1e-2)
    bc.clone_ppo(clone, env, data, bc.BCConfig(epochs=2, critic=False))
    dagger_run.save_policy(folder / dagger_run.POLICY_FILE, (clone, env), lambda path, blob: path.write_bytes(blob))
    dagger_run.save_data(folder / dagger_run.DATA_FILE, data, lambda path, blob: path.write_bytes(blob))
    return folder


@pytest.mark.parametrize("algo, condition", [("ppo", "dapg"), ("sac", "clone")])
def test_a_warm_start_from_a_dagger_run_adopts_its_clone_or_clones_on_its_labels(tmp_path, demo_paths, algo,
                                                                                   condition):
    from cheetah_jax.rl import dagger_run
    from cheetah_jax.rl.train import make_model, warm_start

    run = _dagger_run(tmp_path / "demo" / "dagger", demo_paths)
    cfg = tiny_config(tmp_path, demo_paths, 128, algo, condition)
    cfg = dataclasses.replace(cfg, warmstart=dataclasses.replace(cfg.warmstart, dagger=str(run)))
    env = VecNormalize(BraxVecEnv(2, seed=0, max_episode_steps=50))
    model = make_model(cfg, env, tmp_path / "tb")
    info = warm_start(cfg, model, env, list(demo_paths), dagger_run.clone_of_run(run, cfg.run.env))
    assert info["dagger"] == str(run) and info["labelled_steps"] == 600
    pinned = info["dagger_files"]  # which files of a run that may go on: their digests (no dagger.json here)
    assert pinned["data_steps"] == 600 and "best_round" not in pinned
    assert pinned["sha256"]["policy.zip"] == hashlib.sha256((run / "policy.zip").read_bytes()).hexdigest()
    obs = bc.load_demos(demo_paths).obs[:50]
    if algo == "ppo":  # the very policy of the run, its normaliser, PPO's own initial exploration
        clone, stats = load_policy(run / "policy.zip")
        ours, _ = model.predict(env.normalize_obs(obs), deterministic=True)
        theirs, _ = clone.predict(stats.normalize_obs(obs), deterministic=True)
        np.testing.assert_array_equal(ours, theirs)
        assert th.allclose(model.policy.log_std, th.full_like(model.policy.log_std, cfg.ppo.log_std_init))
        assert len(model.demo_term.actions) == 600  # DAPG's term clones on the run's labels
    else:  # SAC's actor cloned on the labels, the replay buffer prefilled with the demonstrations
        assert len(info["history"]["actor_mse"]) == cfg.warmstart.bc.epochs and info["replay_prefill"] == 600


def test_a_dagger_runs_files_are_pinned_by_digest_and_best_round(tmp_path, demo_paths):
    """A DAgger run that goes on rewrites policy.zip and dagger.npz: a warm start records which round's they were."""
    from cheetah_jax.rl import dagger_run

    run = _dagger_run(tmp_path / "demo" / "dagger", demo_paths)
    rounds = [{"iteration": i, "mean_return": r} for i, r in enumerate((1.0, 3.0, 2.0))]
    (run / dagger_run.LOG_FILE).write_text(json.dumps({"rounds": rounds}))
    before = dagger_run.clone_of_run(run, "halfcheetah").pinned
    assert (before["best_round"], before["best_return"], before["rounds_finished"]) == (1, 3.0, 3)
    dagger_run.save_data(run / dagger_run.DATA_FILE, bc.load_demos(demo_paths[:1]),
                         lambda path, blob: path.write_bytes(blob))  # the run labelled on
    after = dagger_run.clone_of_run(run, "halfcheetah").pinned
    assert after["sha256"]["dagger.npz"] != before["sha256"]["dagger.npz"] and after["data_steps"] == 300
    assert after["sha256"]["policy.zip"] == before["sha256"]["policy.zip"]


def test_a_warm_start_from_a_dagger_run_names_what_is_wrong(tmp_path, demo_paths):
    cfg = tiny_config(tmp_path, demo_paths, 128, "ppo", "dapg")
    with_run = lambda folder, **changes: dataclasses.replace(  # noqa: E731
        cfg, warmstart=dataclasses.replace(cfg.warmstart, dagger=str(folder), **changes))
    with pytest.raises(ConfigError, match="has no policy.zip, policy.pkl, dagger.npz"):
        train(with_run(tmp_path / "nowhere"))
    assert not cfg.run_dir.exists()
    with pytest.raises(ConfigError, match="starts from no clone"):
        load_section(TrainConfig, apply_overrides({}, ["warmstart.dagger='x'"]), "config")
    wide = _dagger_run(tmp_path / "wide", demo_paths, net_arch=(64, 64))
    with pytest.raises(ConfigError, match="differs from the learner's .*run.net_arch = \\[32, 32\\]"):
        train(with_run(wide))
    (wide / "demo.json").write_text(json.dumps({"env": {"name": "halfcheetah_v5"}}))
    with pytest.raises(ConfigError, match="recorded in 'halfcheetah_v5', but run.env = 'halfcheetah'"):
        train(with_run(wide))


def test_missing_demos_is_a_config_error(tmp_path):
    cfg = tiny_config(tmp_path, [str(tmp_path / "none*.npz")], 128)
    with pytest.raises(ConfigError, match="matches no file"):
        train(cfg)


def test_demos_recorded_in_another_env_are_a_config_error(tmp_path, demo_paths):
    demo = tmp_path / "v5" / "demo.npz"
    demo.parent.mkdir()
    demo.write_bytes(Path(demo_paths[0]).read_bytes())
    (demo.parent / "demo.json").write_text(json.dumps({"env": {"name": "halfcheetah_v5"}}))
    cfg = tiny_config(tmp_path, [str(demo)], 128)  # run.env: the stock halfcheetah
    with pytest.raises(ConfigError, match="recorded in 'halfcheetah_v5', but run.env = 'halfcheetah'"):
        train(cfg)
    assert not cfg.run_dir.exists()


def test_the_study_report_judges_the_goal_from_the_mean_curves():
    from cheetah_jax.experiments import load_experiment

    study = load_experiment("warmstart")
    steps, returns = np.array([0, 100, 200, 300]), np.array([10.0, 50.0, 40.0, 90.0])
    assert study.steps_to_hold(steps, returns, 40.0) == 100  # 50 then 40: held from 100
    assert study.steps_to_hold(steps, returns, 50.0) is None  # 50 once, and 90 is the last evaluation
    assert study.steps_to_hold(steps, returns, 50.0, hold=1) == 100
    scratch = {"final_return_mean": 100.0, "mean_curve_steps_to_scratch_final": 1000}
    fast_and_higher = {"final_return_mean": 120.0, "mean_curve_steps_to_scratch_final": 200}
    assert study.goal({"scratch": scratch, "dapg": fast_and_higher}, "dapg", budget=1000)["met"]
    as_high = {**fast_and_higher, "final_return_mean": 100.0}
    assert study.goal({"scratch": scratch, "dapg": as_high}, "dapg", budget=1000)["met"]
    slow = {**fast_and_higher, "mean_curve_steps_to_scratch_final": 400}
    lower = {**fast_and_higher, "final_return_mean": 90.0}
    never = {**fast_and_higher, "mean_curve_steps_to_scratch_final": None}
    for warm in (slow, lower, never):
        assert not study.goal({"scratch": scratch, "dapg": warm}, "dapg", budget=1000)["met"]


def test_bootstrap_intervals_hold_the_mean_and_shrink_to_it_without_spread():
    from cheetah_jax.experiments import load_experiment

    study = load_experiment("warmstart")
    values = np.array([[0.0, 5.0], [10.0, 5.0], [20.0, 5.0], [30.0, 5.0], [40.0, 5.0]])
    low, high = study.bootstrap_mean_interval(values, seed=0)
    assert low[0] < 20.0 < high[0] and 0.0 < low[0] and high[0] < 40.0
    assert low[1] == high[1] == 5.0
    assert np.array_equal(study.bootstrap_mean_interval(values, seed=0)[0], low)  # seeded: the same interval


def _finished_run(runs: Path, condition: str, seed: int, curve: list[float], final: float) -> None:
    """A finished PPO run of the study as the report reads it: progress.json, its cached final evaluation and
    placeholder policy files (the report copies the best run's; it evaluates nothing when the cache matches)."""
    run_dir = runs / f"ppo_{condition}_s{seed}"
    run_dir.mkdir(parents=True)
    budget = 10 * (len(curve) - 1)
    warm = {} if condition == "scratch" else {"demos": [], "held_out_action_mse_before": 0.5,
                                              "held_out_action_mse_after": 0.2}
    progress = {"config": {"run": {"algo": "ppo", "seed": seed, "env": "halfcheetah_v5", "total_timesteps": budget}},
                "condition": condition, "timesteps": budget, "wall_s": 1.0,
                "evaluations": [{"timesteps": 10 * i, "mean_return": r} for i, r in enumerate(curve)],
                **({"warm_start": warm} if warm else {})}
    (run_dir / "progress.json").write_text(json.dumps(progress))
    evaluation = {"mean_return": final, "std_return": 1.0, "mean_forward_speed": final / 1000,
                  "returns": [final - 1.0, final + 1.0]}
    key = {"timesteps": budget, "episodes": 10, "seed": 2024, "env": "halfcheetah_v5"}
    (run_dir / "final_eval.json").write_text(json.dumps({"key": key, "results": {"brax": evaluation,
                                                                                 "mujoco": evaluation}}))
    (run_dir / "policy.zip").write_bytes(f"{condition} {seed}".encode())
    (run_dir / "policy.pkl").write_bytes(b"stats")


def test_the_study_report_reads_finished_runs_into_curves_goals_and_tables(tmp_path):
    from cheetah_jax.experiments import load_experiment

    study = load_experiment("warmstart")
    runs = tmp_path / "runs"
    ramp = [10.0 * i for i in range(11)]  # 0 .. 100 over 100 env steps: scratch
    for seed, final in ((0, 98.0), (1, 102.0)):  # R* = 100
        _finished_run(runs, "scratch", seed, ramp, final)
        _finished_run(runs, "clone", seed, [0.0, 60.0, 100.0, *[110.0] * 8], final + 20)  # holds R* from 20
        _finished_run(runs, "dapg", seed, [50.0, 20.0, 90.0, *[100.0] * 8], final - 30)  # dips; from 30, lower
    _finished_run(runs, "scratch", 2, ramp, 0.0)
    final_eval = json.loads((runs / "ppo_dapg_s0" / "final_eval.json").read_text())  # 68 in Brax, 136 in MuJoCo
    final_eval["results"]["mujoco"] = {"mean_return": 136.0, "std_return": 1.0, "mean_forward_speed": 0.1,
                                       "returns": [135.0, 137.0]}
    (runs / "ppo_dapg_s0" / "final_eval.json").write_text(json.dumps(final_eval))
    progress = json.loads((runs / "ppo_scratch_s2" / "progress.json").read_text())
    (runs / "ppo_scratch_s2" / "progress.json").write_text(json.dumps({**progress, "timesteps": 50}))
    study.write_report(tmp_path, study.ReportSpec())
    summary = json.loads((tmp_path / "summary.json").read_text())["ppo"]
    assert summary["scratch_final_return"] == 100.0 and summary["budget"] == 100  # the unfinished seed 2 is out
    clone, dapg = summary["goal"]["clone"], summary["goal"]["dapg"]
    assert clone["met"] and clone["warm_steps_to_scratch_final"] == 20 and clone["final_return_difference"] == 20
    assert not dapg["met"] and dapg["warm_steps_to_scratch_final"] == 30 and dapg["final_return_difference"] == -30
    assert summary["conditions"]["clone"]["best_run"] == "ppo_clone_s1"
    dapg_runs = summary["conditions"]["dapg"]["runs"]
    assert [(r["start_return"], r["lowest_return_in_first_fifth"]) for r in dapg_runs] == [(50.0, 20.0)] * 2
    assert summary["conditions"]["dapg"]["start_return_mean"] == 50.0
    assert (tmp_path / "best_ppo_clone.zip").read_bytes() == b"clone 1"
    rows = (tmp_path / "curves.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 * 11 and rows[1].startswith("ppo,")
    text = (tmp_path / "README.md").read_text()
    assert "`ppo_scratch_s2` 50" in text and "Goal for `clone`" in text and "**met**" in text and "**missed**" in text
    assert "Transfer: 5 of 6 runs" in text and "outside: `ppo_dapg_s0` 0.50 (-48.1)." in text
    assert (tmp_path / "curves_ppo.png").stat().st_size > 10_000


def test_a_development_study_reads_another_studys_scratch_runs_and_names_their_differences(tmp_path):
    from cheetah_jax.experiments import load_experiment

    study = load_experiment("warmstart")
    finished, dev = tmp_path / "finished", tmp_path / "dev"
    for seed in (0, 1):
        _finished_run(finished / "runs", "scratch", seed, [10.0 * i for i in range(11)], 100.0)
        _finished_run(finished / "runs", "clone", seed, [50.0] * 11, 50.0)  # not a scratch run: not read
        _finished_run(dev / "runs", "imitate", seed, [20.0 * i for i in range(7)], 90.0)  # a shorter budget
    study.write_report(dev, study.ReportSpec(scratch_from=str(finished)))
    summary = json.loads((dev / "summary.json").read_text())
    assert summary["scratch_from"]["runs"] == ["ppo_scratch_s0", "ppo_scratch_s1"]
    assert summary["scratch_from"]["config_differences"]["ppo_scratch_s0"] == {"run.total_timesteps": [100, 60]}
    ppo = summary["ppo"]
    assert set(ppo["conditions"]) == {"scratch", "imitate"} and ppo["scratch_final_return"] == 100.0
    assert ppo["conditions"]["imitate"]["demo_env_steps_offset"] == 0  # no demonstrations: nothing added to x
    assert ppo["goal"]["imitate"]["warm_steps_to_scratch_final"] == 50
    assert "read from `" in (dev / "README.md").read_text() and "`run.total_timesteps`" in (dev / "README.md").read_text()
    with pytest.raises(ConfigError, match="holds no runs/ folder"):
        study.load({"studies": [{"config": "configs/train_ppo.toml"}],
                    "report": {"scratch_from": str(tmp_path / "none")}}, quick=False)


def test_the_study_reruns_the_runs_whose_checkpoints_another_checkout_kept(tmp_path):
    from cheetah_jax.experiments import load_experiment

    study = load_experiment("warmstart")
    runs = tmp_path / "runs"
    for condition, seed in (("scratch", 0), ("scratch", 1), ("clone", 0), ("clone", 1)):
        _finished_run(runs, condition, seed, [0.0, 50.0, 100.0], 100.0)
    for name in ("ppo_scratch_s0", "ppo_scratch_s1", "ppo_clone_s1"):  # committed runs: no checkpoints
        (runs / name / "policy.zip").unlink()
    (runs / "ppo_scratch_s1" / "final_eval.json").unlink()
    progress = json.loads((runs / "ppo_clone_s1" / "progress.json").read_text())
    (runs / "ppo_clone_s1" / "progress.json").write_text(json.dumps({**progress, "timesteps": 10}))
    assert study.stale(runs / "ppo_scratch_s0") is None  # finished and evaluated: the report needs nothing more
    assert study.stale(runs / "ppo_clone_s0") is None  # its checkpoint is here
    assert "neither its final evaluation nor its checkpoint" in study.stale(runs / "ppo_scratch_s1")
    assert "stopped at step 10 and its checkpoint is not here" in study.stale(runs / "ppo_clone_s1")

    (runs / "ppo_scratch_s1" / "policy.zip").write_bytes(b"scratch 1")  # evaluable again
    progress = json.loads((runs / "ppo_scratch_s0" / "progress.json").read_text())
    with pytest.raises(ConfigError, match="final_eval.json is for .* the checkpoint to evaluate is not here"):
        study.evaluate_final(runs / "ppo_scratch_s0", progress, episodes=3, seed=2024)
    (tmp_path / "best_ppo_scratch.zip").write_bytes(b"written by the checkout that trained it")
    for path in (runs / "ppo_clone_s1").iterdir():
        path.unlink()
    (runs / "ppo_clone_s1").rmdir()
    (runs / "ppo_scratch_s1" / "final_eval.json").write_text(
        (runs / "ppo_scratch_s0" / "final_eval.json").read_text().replace('"mean_return": 100.0', '"mean_return": 90.0'))
    study.write_report(tmp_path, study.ReportSpec())
    summary = json.loads((tmp_path / "summary.json").read_text())["ppo"]
    assert summary["conditions"]["scratch"]["best_run"] == "ppo_scratch_s0"  # its checkpoint is not here: file kept
    assert (tmp_path / "best_ppo_scratch.zip").read_bytes() == b"written by the checkout that trained it"
    assert (tmp_path / "best_ppo_clone.zip").read_bytes() == b"clone 0"


def test_the_first_studys_warm_runs_read_as_clone():
    from pathlib import Path

    from cheetah_jax.experiments import load_experiment

    runs = load_experiment("warmstart").load_runs(Path(__file__).resolve().parents[1] / "results/warmstart/first_study_stock/runs")
    assert {(r["dir"].name.split("_")[1], r["condition"]) for r in runs} == {("scratch", "scratch"), ("warm", "clone")}
