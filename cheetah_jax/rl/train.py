"""Train a PPO or SAC policy on the Brax half-cheetah, from scratch or warm-started from demonstrations.

The condition (``warmstart.condition``) is one of
  ``scratch``  RL alone;
  ``clone``    behaviour-cloning initialisation (``cheetah_jax.rl.bc``; SAC: the demonstrations also prefill the
               replay buffer), the first study's "warm";
  ``dapg``     (PPO) the clone, then PPO with a decaying behaviour-cloning term (``cheetah_jax.rl.demo_rl.DAPG``);
  ``rlpd``     (SAC) the clone, critic pre-training on the demonstrations, then a fixed demonstration share of
               every batch (``cheetah_jax.rl.demo_rl.DemoMixReplayBuffer``);
  ``warmup``   the clone as ``clone``, then ``warmstart.warmup.steps`` env steps in which only the critics (SAC) or
               the value net (PPO) learn on what the cloned actor collects (``cheetah_jax.rl.demo_rl.CriticWarmupSAC``,
               ``CriticWarmupPPO``);
  ``rlpd_paper`` (SAC) RLPD as published: no clone and no pre-training, half of every batch from the
               demonstrations from the first step, LayerNorm critics, more updates per env step (``demo_rl``);
               ``warmstart.rlpd_paper.demo_decay_steps`` (and ``rlpd``'s) lets that share decay to zero;
  ``imitate``  RL from scratch whose training reward adds a decaying term for following the plan's reference pose
               (``cheetah_jax.rl.imitation``): no demonstrations, no tracker, no clone.
With ``warmstart.dagger`` (a DAgger run's folder, :mod:`cheetah_jax.rl.dagger`) the clone is that run's instead: PPO
adopts its policy (weights, normaliser; ``log sigma`` at ``ppo.log_std_init``), DAPG's term and SAC's actor clone on its
labelled states; the replay prefill and RLPD keep the demonstrations.
Every cloning condition starts SAC without the random-action warm-up (``learning_starts = 0``); everything else
(networks, entropy settings, update ratio, normalisation) is the same config for all conditions.

Read top to bottom: the typed config, then :func:`train`, which
  1. builds the vectorised Brax env ``run.env`` (``BraxVecEnv`` -> ``VecMonitor`` -> ``VecNormalize``),
  2. resumes from the run directory's checkpoint if there is one, else creates the model and, for a
     warm start, behaviour-clones it on the demonstrations and sets up what its condition adds,
  3. learns, evaluating the deterministic policy every ``eval_every`` steps and checkpointing at the first
     rollout boundary after every ``checkpoint_every`` steps, with TensorBoard logs under ``tensorboard/``.

A checkpoint is one file, ``checkpoint.pkl``, written atomically: the model, the VecNormalize statistics, SAC's
replay buffer (with ``rlpd``'s demonstration buffer), the progress, and what SB3's own files leave out: the torch,
NumPy, Python and action-space RNG states, the Brax envs' states and key, the last observations and episode starts,
VecNormalize's running returns, VecMonitor's episode counters and ``dapg``'s term (update count, sampler state).
It is taken only between rollouts (after an update, before the next rollout), so a run killed at any moment and
resumed continues from its last checkpoint bit for bit as the uninterrupted run does (tests/test_interruption.py
checks the evaluations). After it, the published copies ``policy.zip``,
``policy.pkl`` (VecNormalize) and ``progress.json`` are written, each atomically, for readers. A run directory
from before ``checkpoint.pkl`` is resumed from those published files (SAC also ``replay_buffer.pkl``), with fresh
RNG and env states; one saved with ``warmstart.enabled`` (before the conditions) reads as ``clone`` or ``scratch``.
"""

from __future__ import annotations

import dataclasses
import glob
import io
import json
import logging
import pickle
import random
import re
import time
from pathlib import Path
from typing import Literal

import numpy as np
import torch as th
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize
from tqdm import tqdm

from cheetah_jax.config import ConfigError, apply_overrides, config_to_dict, load_section, load_toml
from cheetah_jax.io import atomic_write_bytes, provenance, write_json
from cheetah_jax.rl import bc, dagger_run, demo_rl, imitation
from cheetah_jax.rl.evaluate import evaluate_model, load_policy
from cheetah_jax.rl.envs import BRAX_ENVS
from cheetah_jax.rl.vecenv import ENV_NAME, BraxVecEnv

log = logging.getLogger(__name__)

#: The conditions and the algorithms each applies to.
CONDITIONS = {"scratch": ("ppo", "sac"), "clone": ("ppo", "sac"), "dapg": ("ppo",), "rlpd": ("sac",),
              "warmup": ("ppo", "sac"), "rlpd_paper": ("sac",), "imitate": ("ppo", "sac")}
Condition = Literal["scratch", "clone", "dapg", "rlpd", "warmup", "rlpd_paper", "imitate"]
POLICY_FILE, STATS_FILE, PROGRESS_FILE, BUFFER_FILE = "policy.zip", "policy.pkl", "progress.json", "replay_buffer.pkl"
CHECKPOINT_FILE = "checkpoint.pkl"


# ------------------------------------------------------------------------------------------------ config
@dataclasses.dataclass(frozen=True)
class RunConfig:
    name: str = "ppo"  # run directory is out_dir/<name>_<condition>_s<seed>
    algo: Literal["ppo", "sac"] = "ppo"  # RL algorithm
    env: str = ENV_NAME  # Brax environment: halfcheetah (stock model) or halfcheetah_v5 (Gymnasium's model)
    seed: int = 0  # seeds torch, numpy, the env's JAX key and the cloning shuffles
    total_timesteps: int = 200_000  # environment steps (all envs together)
    num_envs: int = 16  # vmapped Brax envs
    max_episode_steps: int = 1000  # truncation length
    out_dir: str = "results/warmstart/runs"  # parent of the run directory
    eval_every: int = 20_000  # env steps between evaluations
    eval_episodes: int = 4  # evaluation episodes (run in parallel, deterministic policy)
    eval_seed: int = 12345  # evaluation env seed, the same for every run so curves are comparable
    checkpoint_every: int = 50_000  # env steps between checkpoints
    torch_threads: int = 1  # torch intra-op threads (the machine is shared)
    net_arch: tuple[int, ...] = (256, 256)  # hidden layers of actor and critic

    def validate(self) -> None:
        if self.env not in BRAX_ENVS:
            raise ConfigError(f"run.env = '{self.env}' is unknown: choose one of {list(BRAX_ENVS)}")
        for name in ("total_timesteps", "num_envs", "max_episode_steps", "eval_every", "eval_episodes",
                     "checkpoint_every", "torch_threads"):
            if getattr(self, name) < 1:
                raise ConfigError(f"run.{name} = {getattr(self, name)} is impossible: it must be >= 1")


@dataclasses.dataclass(frozen=True)
class NormalizeConfig:
    obs: bool = True  # normalise observations with running statistics
    reward: bool = True  # scale rewards by the running std of the discounted return
    clip_obs: float = 10.0  # clip normalised observations to +-clip_obs


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    learning_rate: float = 3e-4  # Adam step size
    n_steps: int = 128  # rollout steps per env between updates
    batch_size: int = 256  # minibatch size
    n_epochs: int = 10  # passes over each rollout
    gamma: float = 0.99  # discount
    gae_lambda: float = 0.95  # GAE lambda
    clip_range: float = 0.2  # PPO ratio clip
    ent_coef: float = 0.0  # entropy bonus
    vf_coef: float = 0.5  # value loss weight
    max_grad_norm: float = 0.5  # gradient clipping
    log_std_init: float = 0.0  # initial log sigma of a scratch policy


@dataclasses.dataclass(frozen=True)
class SACConfig:
    learning_rate: float = 3e-4  # Adam step size
    buffer_size: int = 300_000  # replay capacity (transitions)
    learning_starts: int = 5_000  # random-action steps before learning (scratch); warm starts skip it
    batch_size: int = 256  # minibatch size
    tau: float = 0.005  # target smoothing
    gamma: float = 0.99  # discount
    train_freq: int = 1  # vector steps between updates
    gradient_steps: int = 4  # gradient steps per update
    ent_coef: str | float = "auto"  # entropy weight alpha: a number, or "auto" / "auto_<initial>" (learned)

    def validate(self) -> None:
        if isinstance(self.ent_coef, str) and not re.fullmatch(r"auto(_\d+(\.\d*)?([eE][-+]?\d+)?)?", self.ent_coef):
            raise ConfigError(f"sac.ent_coef = '{self.ent_coef}' is not allowed: give a number, 'auto' or "
                              "'auto_<initial value>', e.g. 'auto_0.1'")


@dataclasses.dataclass(frozen=True)
class WarmStartConfig:
    condition: Condition = "scratch"  # scratch | clone | dapg (PPO) | rlpd (SAC) | warmup | imitate: module docstring
    demos: tuple[str, ...] = ("results/demos/*/demo.npz",)  # glob patterns of demonstration files
    bc: bc.BCConfig = bc.BCConfig()  # cloning settings (every condition but scratch)
    dapg: demo_rl.DAPGConfig = demo_rl.DAPGConfig()  # the decaying cloning term (condition dapg)
    rlpd: demo_rl.RLPDConfig = demo_rl.RLPDConfig()  # critic pre-training and demo share (condition rlpd)
    warmup: demo_rl.WarmupConfig = demo_rl.WarmupConfig()  # critic-only (SAC) or value-only (PPO) steps after the
    # clone (condition warmup)
    rlpd_paper: demo_rl.RLPDPaperConfig = demo_rl.RLPDPaperConfig()  # RLPD as published (condition rlpd_paper)
    imitate: imitation.ImitateConfig = imitation.ImitateConfig()  # the plan's pose term (condition imitate)
    dagger: str = ""  # a DAgger run's folder (cheetah-jax demos CONFIG --dagger) to start from instead of a clone of
    # the demonstrations: PPO adopts its policy.zip (weights and normaliser, log sigma at ppo.log_std_init; the value
    # net as DAgger left it, untrained, since DAgger fits the actor alone) and DAPG's
    # term clones on its labelled states (dagger.npz); SAC's actor is cloned on them. The replay prefill and RLPD
    # keep the demonstrations (a labelled state's next state followed the executed action, not the label)
    freeze_obs_stats: bool = False  # keep the observation statistics the clone was fit with for the whole run
    # (VecNormalize stops updating them; rewards still scale): the exploring rollouts' states otherwise shift what
    # the cloned network sees (results/warmstart_dev_dagger_warmup/20261224T053059Z/README.md)
    freeze_obs_stats_until: int = 0  # with freeze_obs_stats: the env step from which the statistics move again (at
    # the first rollout after it); 0: frozen for the whole run
    critic_layer_norm: bool = False  # SAC: LayerNorm critics (demo_rl.LayerNormSACPolicy, rlpd_paper's always) for
    # any condition, against critics that extrapolate from a clone's narrow actions; it did not keep the DAgger
    # clone from falling (results/warmstart_dev_sac_dagger_layernorm/)

    @property
    def uses_demos(self) -> bool:
        """Whether the condition learns from the demonstration files."""
        return self.condition not in ("scratch", "imitate")

    @property
    def clones(self) -> bool:
        """Whether the condition starts from a behaviour clone of the demonstrations."""
        return self.uses_demos and self.condition != "rlpd_paper"

    def validate(self) -> None:
        if self.dagger and not self.clones:
            raise ConfigError(f"warmstart.dagger is set, but condition '{self.condition}' starts from no clone: use "
                              "clone, warmup, dapg (PPO) or rlpd (SAC), or leave warmstart.dagger empty")
        if self.freeze_obs_stats_until < 0 or (self.freeze_obs_stats_until and not self.freeze_obs_stats):
            raise ConfigError(f"warmstart.freeze_obs_stats_until = {self.freeze_obs_stats_until}: it must be >= 0, "
                              "and > 0 only with warmstart.freeze_obs_stats = true")
        if self.freeze_obs_stats and not self.clones:
            raise ConfigError(f"warmstart.freeze_obs_stats keeps a clone's observation statistics, but condition "
                              f"'{self.condition}' starts from no clone: set it false, or use clone, warmup, dapg "
                              "or rlpd")
        if self.condition == "imitate" and not self.imitate.plan:
            raise ConfigError("warmstart.condition = 'imitate' needs warmstart.imitate.plan: the periodic plan to "
                              "follow, e.g. 'results/demos/v5/plans/v2.50.json'")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    run: RunConfig = RunConfig()
    normalize: NormalizeConfig = NormalizeConfig()
    ppo: PPOConfig = PPOConfig()
    sac: SACConfig = SACConfig()
    warmstart: WarmStartConfig = WarmStartConfig()

    def validate(self) -> None:
        if self.run.algo not in CONDITIONS[self.warmstart.condition]:
            raise ConfigError(f"warmstart.condition = '{self.warmstart.condition}' does not apply to run.algo = "
                              f"'{self.run.algo}': choose one of "
                              f"{[c for c, algos in CONDITIONS.items() if self.run.algo in algos]}")
        for knob in ("actor_bc", "behaviour_noise"):
            if getattr(self.warmstart.warmup, knob) > 0 and (self.run.algo, self.condition) != ("sac", "warmup"):
                raise ConfigError(f"warmstart.warmup.{knob} belongs to SAC's condition warmup, not to run.algo = "
                                  f"'{self.run.algo}' with condition '{self.condition}': set it to 0")
        if self.warmstart.critic_layer_norm and self.run.algo != "sac":
            raise ConfigError(f"warmstart.critic_layer_norm applies to SAC's critics, not to run.algo = "
                              f"'{self.run.algo}': set it false")

    @property
    def condition(self) -> str:
        return self.warmstart.condition

    @property
    def run_dir(self) -> Path:
        return Path(self.run.out_dir) / f"{self.run.name}_{self.condition}_s{self.run.seed}"


def load_train_config(path: str | Path, overrides=()) -> TrainConfig:
    return load_section(TrainConfig, apply_overrides(load_toml(path), overrides), "config")


def demo_paths(cfg: WarmStartConfig, env_name: str) -> list[str]:
    """The demonstration files of ``warmstart.demos``, each checked to come from ``env_name`` (the env named in
    the ``demo.json`` beside it; files without one are taken as they are)."""
    paths = sorted({p for pattern in cfg.demos for p in glob.glob(pattern)})
    if not paths:
        raise ConfigError(f"warmstart.demos = {list(cfg.demos)} matches no file: make demos first (cheetah-jax demos)")
    for path in paths:
        recorded_in = demo_env(path)
        if recorded_in not in (None, env_name):
            raise ConfigError(f"{path} was recorded in '{recorded_in}', but run.env = '{env_name}': warm-start from "
                              f"demonstrations of the same env (cheetah-jax demos configs/demos_v5.toml records "
                              f"halfcheetah_v5 ones) or set run.env")
    return paths


def demo_meta(path: str | Path) -> dict:
    """The ``demo.json`` beside a demonstration file (how it was recorded), or {} without one."""
    meta = Path(path).with_name("demo.json")
    return json.loads(meta.read_text()) if meta.is_file() else {}


def demo_env(path: str | Path) -> str | None:
    """The env a demonstration file was recorded in (None if its ``demo.json`` is missing)."""
    return demo_meta(path).get("env", {}).get("name")


# ------------------------------------------------------------------------------------------------ model
def algorithm(cfg: TrainConfig) -> type[PPO] | type[SAC]:
    if cfg.run.algo == "ppo":
        return {"dapg": demo_rl.DAPG, "warmup": demo_rl.CriticWarmupPPO}.get(cfg.condition, PPO)
    return demo_rl.CriticWarmupSAC if cfg.condition == "warmup" else SAC


def make_model(cfg: TrainConfig, env: VecNormalize, tensorboard_dir: Path) -> PPO | SAC:
    common = dict(seed=cfg.run.seed, verbose=0, tensorboard_log=str(tensorboard_dir), device="cpu")
    if cfg.run.algo == "ppo":
        hyper = dataclasses.asdict(cfg.ppo)
        log_std_init = hyper.pop("log_std_init")
        policy_kwargs = dict(net_arch=dict(pi=list(cfg.run.net_arch), vf=list(cfg.run.net_arch)),
                             log_std_init=log_std_init)
        model = algorithm(cfg)("MlpPolicy", env, policy_kwargs=policy_kwargs, **hyper, **common)
        if cfg.condition == "warmup":
            model.actor_frozen_until = cfg.warmstart.warmup.steps
        return model
    policy_kwargs = dict(net_arch=list(cfg.run.net_arch))
    hyper = dataclasses.asdict(cfg.sac)
    if cfg.warmstart.uses_demos:  # a clone acts well from the start; rlpd_paper has the demonstrations in every batch
        hyper["learning_starts"] = 0
    if cfg.condition in ("rlpd", "rlpd_paper"):
        share = getattr(cfg.warmstart, cfg.condition)
        hyper.update(replay_buffer_class=demo_rl.DemoMixReplayBuffer,
                     replay_buffer_kwargs=dict(demo_ratio=share.demo_ratio, demo_decay_steps=share.demo_decay_steps))
    if cfg.condition == "rlpd_paper":
        hyper["gradient_steps"] = cfg.warmstart.rlpd_paper.gradient_steps
    policy = demo_rl.LayerNormSACPolicy if cfg.condition == "rlpd_paper" or cfg.warmstart.critic_layer_norm \
        else "MlpPolicy"
    model = algorithm(cfg)(policy, env, policy_kwargs=policy_kwargs, **hyper, **common)
    if cfg.condition == "warmup":
        model.actor_frozen_until = cfg.warmstart.warmup.steps
        model.behaviour_noise = cfg.warmstart.warmup.behaviour_noise
    return model


def warm_start(cfg: TrainConfig, model: PPO | SAC, env: VecNormalize, paths: list[str],
               from_dagger: dagger_run.DaggerClone | None = None) -> dict:
    """Behaviour-clone ``model`` on the demonstrations in ``paths`` (or start it from ``from_dagger``, the clone and
    labelled states of ``warmstart.dagger``: :func:`cheetah_jax.rl.dagger_run.clone_of_run`), then set up what the
    condition adds; returns what to record about it."""
    demos = bc.load_demos(paths)
    labelled, info = demos, {}
    if from_dagger is not None:
        policy_file, labelled, pinned = from_dagger
        info = {"dagger": cfg.warmstart.dagger, "labelled_steps": len(labelled.rewards), "dagger_files": pinned}
    train_part, held_out = bc.split_holdout(labelled, cfg.warmstart.bc.holdout)
    bc.init_normalization(env, train_part, cfg.warmstart.bc.var_floor)
    error_before = bc.action_error(model, env, held_out)
    if from_dagger is not None and cfg.run.algo == "ppo":
        try:
            bc.adopt_ppo(model, env, *load_policy(policy_file), cfg.ppo.log_std_init)
        except ValueError as error:
            raise ConfigError(f"warmstart.dagger = '{cfg.warmstart.dagger}': {error} (run.net_arch = "
                              f"{list(cfg.run.net_arch)}): train the DAgger run with this training config") from None
        history = {"adopted": str(policy_file)}
    else:
        clone = bc.clone_ppo if cfg.run.algo == "ppo" else bc.clone_sac
        history = clone(model, env, train_part, cfg.warmstart.bc, held_out)
    info = {
        **info,
        "demos": paths,
        "train_steps": len(train_part.rewards),
        "held_out_steps": len(held_out.rewards),
        "held_out_action_mse_before": error_before,
        "held_out_action_mse_after": bc.action_error(model, env, held_out),
        "history": history,
    }
    if cfg.condition in ("clone", "warmup") and cfg.run.algo == "sac":
        info["replay_prefill"] = bc.add_transitions(model.replay_buffer, demos)
        if cfg.condition == "warmup" and cfg.warmstart.warmup.actor_bc > 0:
            model.actor_term = demo_rl.ActorCloningTerm.create(labelled, cfg.warmstart.warmup, cfg.run.seed)
    elif cfg.condition == "dapg":
        model.demo_term = demo_rl.DemoTerm.create(labelled, cfg.warmstart.dapg, cfg.run.seed)
    elif cfg.condition == "rlpd":
        info["demo_buffer"] = model.replay_buffer.set_demonstrations(demos)
        info["critic_pretraining"] = demo_rl.pretrain_critic(model, cfg.warmstart.rlpd)
    if cfg.warmstart.freeze_obs_stats:
        bc.freeze_obs_stats(env)
    return info


# ------------------------------------------------------------------------------------------------ checkpoints
def _loop_state(model: PPO | SAC, env: VecNormalize) -> dict:
    """What a rollout boundary holds beyond SB3's model file: RNG states, env states, last observations."""
    monitor, brax = env.venv, env.unwrapped
    return {"torch_rng": th.get_rng_state(), "numpy_rng": np.random.get_state(), "python_rng": random.getstate(),
            "action_space_rng": model.action_space.np_random.bit_generator.state,
            "last_obs": model._last_obs, "last_episode_starts": model._last_episode_starts,
            "last_original_obs": model._last_original_obs, "returns": env.returns,
            "monitor": (monitor.episode_returns, monitor.episode_lengths, monitor.episode_count),
            "brax": brax.snapshot(), "demo_term": getattr(model, "demo_term", None),
            "actor_term": getattr(model, "actor_term", None)}


def _restore_loop_state(model: PPO | SAC, env: VecNormalize, state: dict) -> None:
    monitor, brax = env.venv, env.unwrapped
    th.set_rng_state(state["torch_rng"])
    np.random.set_state(state["numpy_rng"])
    random.setstate(state["python_rng"])
    model.action_space.np_random.bit_generator.state = state["action_space_rng"]
    model._last_obs, model._last_episode_starts = state["last_obs"], state["last_episode_starts"]
    model._last_original_obs, env.returns = state["last_original_obs"], state["returns"]
    monitor.episode_returns, monitor.episode_lengths, monitor.episode_count = state["monitor"]
    brax.restore(state["brax"])
    if isinstance(model, demo_rl.DAPG):
        model.demo_term = state["demo_term"]
    if isinstance(model, demo_rl.CriticWarmupSAC):
        model.actor_term = state.get("actor_term")  # a checkpoint from before the term existed has none


def _model_bytes(model: PPO | SAC) -> bytes:
    buffer = io.BytesIO()
    model.save(buffer)
    return buffer.getvalue()


def save_checkpoint(run_dir: Path, model: PPO | SAC, env: VecNormalize, progress: dict) -> None:
    """Write ``checkpoint.pkl`` (everything a bit-exact resume needs, one atomic file), then the published copies."""
    progress = {**progress, "timesteps": int(model.num_timesteps)}
    policy, stats = _model_bytes(model), pickle.dumps(env)
    checkpoint = {"policy": policy, "stats": stats, "progress": progress, "loop": _loop_state(model, env),
                  "replay_buffer": model.replay_buffer if isinstance(model, SAC) else None}
    atomic_write_bytes(run_dir / CHECKPOINT_FILE, pickle.dumps(checkpoint))
    atomic_write_bytes(run_dir / POLICY_FILE, policy)
    atomic_write_bytes(run_dir / STATS_FILE, stats)
    write_json(run_dir / PROGRESS_FILE, progress)


def has_checkpoint(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a checkpoint to resume or evaluate (its ``checkpoint.pkl``, or a run's from before it)."""
    return (run_dir / CHECKPOINT_FILE).is_file() or (run_dir / POLICY_FILE).is_file()


def load_checkpoint(cfg: TrainConfig, venv: VecMonitor, tensorboard_dir: Path):
    """The model, env and progress of ``cfg.run_dir``'s last checkpoint, with its loop state restored."""
    run_dir = cfg.run_dir
    if not (run_dir / CHECKPOINT_FILE).is_file():  # a run from before checkpoint.pkl: its published files
        checkpoint = {"policy": (run_dir / POLICY_FILE).read_bytes(), "stats": (run_dir / STATS_FILE).read_bytes(),
                      "progress": json.loads((run_dir / PROGRESS_FILE).read_text()), "loop": None,
                      "replay_buffer": pickle.loads((run_dir / BUFFER_FILE).read_bytes())
                      if (run_dir / BUFFER_FILE).is_file() else None}
    else:
        checkpoint = pickle.loads((run_dir / CHECKPOINT_FILE).read_bytes())
    env = pickle.loads(checkpoint["stats"])
    env.set_venv(venv)
    model = algorithm(cfg).load(io.BytesIO(checkpoint["policy"]), env=env, device="cpu",
                                tensorboard_log=str(tensorboard_dir))
    if checkpoint["replay_buffer"] is not None:
        model.replay_buffer = checkpoint["replay_buffer"]
    if checkpoint["loop"] is not None:
        _restore_loop_state(model, env, checkpoint["loop"])
    return model, env, checkpoint["progress"]


class EvalAndCheckpoint(BaseCallback):
    """Every ``eval_every`` steps: evaluate and log; at the first rollout start after every ``checkpoint_every``
    steps: checkpoint (between rollouts, so that a resume is exact); a tqdm bar."""

    def __init__(self, cfg: TrainConfig, env: VecNormalize, progress: dict,
                 imitate: imitation.ImitationReward | None = None):
        super().__init__()
        self.cfg, self.env, self.progress, self.imitate = cfg, env, progress, imitate
        self.eval_env = BraxVecEnv(cfg.run.eval_episodes, seed=cfg.run.eval_seed,
                                   max_episode_steps=cfg.run.max_episode_steps, env_name=cfg.run.env)
        self.bar = None

    def evaluate(self) -> None:
        result = evaluate_model(self.model, self.eval_env, self.env, self.cfg.run.eval_seed)
        row = {"timesteps": int(self.model.num_timesteps), "wall_s": self.progress["wall_s"] + self.elapsed(),
               **{k: result[k] for k in ("mean_return", "std_return", "mean_forward_speed")}}
        if self.imitate is not None:  # the pose term's weight and its last mean reward, beside the task return
            row.update(imitate_weight=self.imitate.last_weight, imitate_pose_reward=self.imitate.last_pose_reward)
            self.logger.record("imitate/weight", row["imitate_weight"])
            self.logger.record("imitate/pose_reward", row["imitate_pose_reward"])
        if isinstance(getattr(self.model, "replay_buffer", None), demo_rl.DemoMixReplayBuffer):  # rlpd: the demo share
            row["demo_share"] = self.model.replay_buffer.demo_share
            self.logger.record("train/demo_share", row["demo_share"])
        self.progress["evaluations"].append(row)
        self.logger.record("eval/mean_return", row["mean_return"])
        self.logger.record("eval/mean_forward_speed", row["mean_forward_speed"])
        log.info("%s step %d: eval return %.1f +- %.1f, speed %.2f m/s", self.cfg.run_dir.name, row["timesteps"],
                 row["mean_return"], row["std_return"], row["mean_forward_speed"])

    def elapsed(self) -> float:
        return time.perf_counter() - self.started

    def checkpoint(self) -> None:
        self.progress["wall_s"] += self.elapsed()
        self.started = time.perf_counter()
        save_checkpoint(self.cfg.run_dir, self.model, self.env, self.progress)

    def _on_training_start(self) -> None:
        self.started = time.perf_counter()
        self.checkpointed = self.model.num_timesteps
        self.bar = tqdm(total=self.cfg.run.total_timesteps, initial=self.model.num_timesteps, unit="step",
                        desc=self.cfg.run_dir.name, mininterval=10)
        if not self.progress["evaluations"]:
            self.evaluate()

    def _on_rollout_start(self) -> None:
        steps, every = self.model.num_timesteps, self.cfg.run.checkpoint_every
        until = self.cfg.warmstart.freeze_obs_stats_until
        if until and steps >= until:
            bc.unfreeze_obs_stats(self.env)
        if steps // every != self.checkpointed // every:
            self.checkpoint()
            self.checkpointed = steps

    def _on_step(self) -> bool:
        steps, n = self.model.num_timesteps, self.training_env.num_envs
        self.bar.update(n)
        if steps // self.cfg.run.eval_every != (steps - n) // self.cfg.run.eval_every:
            self.evaluate()
        return True

    def _on_training_end(self) -> None:
        if self.progress["evaluations"][-1]["timesteps"] != self.model.num_timesteps:
            self.evaluate()
        self.checkpoint()


# ------------------------------------------------------------------------------------------------ train
def _upgraded(config: dict) -> dict:
    """A saved config in today's keys: one saved before the conditions has ``warmstart.enabled``."""
    warmstart = dict(config.get("warmstart", {}))
    if "enabled" in warmstart:
        warmstart["condition"] = "clone" if warmstart.pop("enabled") else "scratch"
    return {**config, "warmstart": warmstart}


def _without_budget(config: dict) -> dict:
    """A config, completed with today's defaults (a run saved before a key existed resumes), minus
    run.total_timesteps: a run may be resumed with a larger budget."""
    config = config_to_dict(load_section(TrainConfig, _upgraded(config), "saved config"))
    return {**config, "run": {k: v for k, v in config["run"].items() if k != "total_timesteps"}}


def train(cfg: TrainConfig) -> dict:
    """Train (or resume) the run ``cfg.run_dir``; returns its progress (config, evaluations, warm start)."""
    run_dir = cfg.run_dir
    paths = demo_paths(cfg.warmstart, cfg.run.env) if cfg.warmstart.uses_demos else []
    if (run_dir / PROGRESS_FILE).is_file() and not has_checkpoint(run_dir):
        raise ConfigError(f"{run_dir} has {PROGRESS_FILE} but no checkpoint ({CHECKPOINT_FILE} and {POLICY_FILE} "
                          f"are not kept in git): delete {run_dir} to rerun it from step 0")
    fresh = not has_checkpoint(run_dir)
    from_dagger = dagger_run.clone_of_run(cfg.warmstart.dagger, cfg.run.env) if cfg.warmstart.dagger and fresh else None
    run_dir.mkdir(parents=True, exist_ok=True)
    th.set_num_threads(cfg.run.torch_threads)
    set_random_seed(cfg.run.seed)
    gamma = cfg.ppo.gamma if cfg.run.algo == "ppo" else cfg.sac.gamma
    brax_env = BraxVecEnv(cfg.run.num_envs, seed=cfg.run.seed, max_episode_steps=cfg.run.max_episode_steps,
                          env_name=cfg.run.env)
    imitate = None
    if cfg.condition == "imitate":
        imitate = imitation.ImitationReward(
            brax_env, imitation.reference_poses(cfg.warmstart.imitate.plan, cfg.run.env), cfg.warmstart.imitate)
    venv = VecMonitor(brax_env if imitate is None else imitate)
    tensorboard_dir = run_dir / "tensorboard"

    if not fresh:
        model, env, progress = load_checkpoint(cfg, venv, tensorboard_dir)
        if _without_budget(progress["config"]) != _without_budget(config_to_dict(cfg)):
            raise ConfigError(f"{run_dir} holds a run with another config: use another run.name or delete it")
        if imitate is not None:
            imitate.timesteps = model.num_timesteps
        log.info("resuming %s at step %d", run_dir, model.num_timesteps)
    else:
        env = VecNormalize(venv, norm_obs=cfg.normalize.obs, norm_reward=cfg.normalize.reward,
                           clip_obs=cfg.normalize.clip_obs, gamma=gamma)
        model = make_model(cfg, env, tensorboard_dir)
        progress = {"config": config_to_dict(cfg), "provenance": provenance(), "condition": cfg.condition,
                    "evaluations": [], "wall_s": 0.0}
        if cfg.condition == "rlpd_paper":
            progress["warm_start"] = {"demos": paths,
                                      "demo_buffer": model.replay_buffer.set_demonstrations(bc.load_demos(paths))}
        elif cfg.warmstart.clones:
            started = time.perf_counter()
            progress["warm_start"] = warm_start(cfg, model, env, paths, from_dagger)
            progress["warm_start"]["wall_s"] = time.perf_counter() - started
            log.info("behaviour cloning: held-out action MSE %.4f -> %.4f",
                     progress["warm_start"]["held_out_action_mse_before"],
                     progress["warm_start"]["held_out_action_mse_after"])
            if "critic_pretraining" in progress["warm_start"]:
                fit = progress["warm_start"]["critic_pretraining"]
                log.info("critic pre-training, %d steps: demo TD loss %.3g -> %.3g, mean Q %.1f -> %.1f",
                         fit["steps"], fit["before"]["td_loss"], fit["after"]["td_loss"], fit["before"]["q_mean"],
                         fit["after"]["q_mean"])

    remaining = cfg.run.total_timesteps - model.num_timesteps
    if remaining > 0:
        callback = EvalAndCheckpoint(cfg, env, progress, imitate)
        try:
            model.learn(remaining, callback=callback, reset_num_timesteps=False, tb_log_name="run")
        finally:  # closed here, so an interrupted run's bar ends before the line that says how to resume
            if callback.bar is not None:
                callback.bar.close()
    env.close()
    return {**progress, "timesteps": int(model.num_timesteps)}  # as progress.json has it (a fresh run's dict lacks it)
