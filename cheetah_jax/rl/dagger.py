"""DAgger with the MPC tracker as the expert: a clone that has seen, and been corrected in, its own states.

A clone fitted to the expert's demonstrations only sees the expert's states; its small errors take it elsewhere,
where it has no data, and the errors compound (Ross et al. 2011). DAgger aggregates:

    D_0 = the demonstrations (s, a*(s)) of the MPC tracker (``demo.npz``), or with ``data_from`` another run's
          aggregated data (its ``dagger.npz``: a new fitting recipe continued on labels already paid for)
    for i = 0, 1, ...:
        pi_i  = behaviour clone on D_i: a fresh PPO policy (``bc.clone_ppo``), or with ``warm`` pi_{i-1} cloned
                on for ``bc.epochs`` more epochs, its normaliser kept from round 0; with ``fit_seeds`` = K > 1,
                the best of K fresh clones (fit seeds ``bc.seed`` + 0..K-1) by their mean return over
                ``select_episodes`` episodes from other random starts than the evaluation's (seed ``select_seed``)
        R_i   = mean return of pi_i over ``eval_episodes`` episodes from the env's random starts
        stop when R_i >= target x R_demo (the demonstrations' mean return) or after ``iterations`` rounds
        D_i+1 = D_i + {(s, a*(s)) : s visited by pi_i, mixed with the expert}           (``mpc.make_mpc_labeller``)

The labelled episodes execute the expert's own action with probability beta_i = ``beta`` x ``beta_decay`` ** i
at each step, the learner's otherwise (Ross et al.'s mixture: beta = 1, beta_decay = 0.5 gives beta_i = 0.5^i).
The expert label a*(s) is the MPC's first action re-planned from the state s (with ``label_draws`` > 1, the mean of
that many re-plans with independent noise: the sampling MPC's labels are noisy), over the reference window at the
phase the state is nearest to (``mpc.nearest_phase``: the clone keeps no clock, so neither may the expert), with
the MPC options the demonstration was recorded with, against the demonstration's own reference
(``demos.expert_targets``: a plan's cycle, or the whole rollout of the policy a demonstration tracked). The
learner's episodes start from the env's random resets (seeds ``seed + 1000 i + e``), as the evaluation's (seed
``eval_seed``) and RL's do.

The learner runs inside the jitted labeller as a JAX port of the SB3 policy's deterministic action
(:mod:`cheetah_jax.rl.jax_policy`).

Every round also measures the clone's fit (``dagger.json``): the action mean squared error of pi_i on its training
data D_i (``train_mse``) and on the labels of its own states, before it is refitted on them (``own_mse``: the error
DAgger corrects), and the returns of the labelled episodes as executed (``label_returns``: the expert's own returns
from random starts where beta_i = 1).

Outputs, in the demonstration's folder (or its ``subfolder``): ``policy.zip`` + ``policy.pkl`` (the best clone and
its VecNormalize, loadable by SB3 and ``cheetah-jax evaluate``), ``dagger.json`` (per round: data size, labels, the
clone's returns and errors, wall time and simulator steps: labelling costs ``label_draws x samples x horizon x
iterations + 1`` env steps per label, evaluation one per step) and ``dagger.npz`` (the aggregated data); with
``warm``, also ``last_clone.zip`` + ``.pkl`` (the clone the next round continues). All are written after every round, so a run
that stops resumes at its next round (``dagger.json``'s options must match, but for ``iterations`` and ``target``:
a run that stopped at its round limit continues when the limit is raised).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Callable

import numpy as np

from cheetah_jax.config import ConfigError
from cheetah_jax.rl.bc import BCConfig, Demos, epoch_kept, segments
from cheetah_jax.rl.dagger_run import (DATA_FILE, LAST_CLONE_FILE, LOG_FILE, POLICY_FILE, load_data, save_data,
                                       save_policy)
from cheetah_jax.rl.jax_policy import jax_policy, policy_action


@dataclasses.dataclass(frozen=True)
class DaggerOptions:
    demo: str = ""  # the demonstration (a [[plan]] name of the demos config) to copy; its folder gets the policy
    subfolder: str = ""  # the run's files go to the demonstration's folder / subfolder ("": the folder itself)
    train_config: str = "configs/train_ppo.toml"  # the learner's algorithm (PPO), network and normaliser
    iterations: int = 4  # labelling rounds at most
    episodes: int = 4  # learner episodes labelled per round (vmapped)
    steps: int = 250  # steps of each labelled episode
    beta: float = 0.0  # round 0's probability that a labelled step executes the expert's action, not the learner's
    beta_decay: float = 1.0  # round i's probability is beta x beta_decay ** i (1: the same every round)
    label_draws: int = 1  # MPC re-plans averaged into each label, each with its own noise (1: one, as recorded)
    carry_plan: bool = True  # the expert's residual plan carried from step to step, as the tracker does; false: every
    # label re-planned from plain PD, a function of the state alone (the clone sees no plan)
    warm: bool = False  # true: each round continues the previous round's clone; false: a fresh clone each round
    eval_episodes: int = 10  # closed-loop episodes of each clone, from the env's random starts
    eval_steps: int = 1000  # steps of each evaluation episode (the env's episode length)
    eval_seed: int = 12345  # the evaluation envs' seed (the same for every round)
    target: float = 0.9  # stop once a clone returns this share of the demonstrations' mean return
    seed: int = 0  # labelling episodes' reset and MPC seeds
    data_from: str = ""  # another run's subfolder of the demonstration's folder: its dagger.npz is D_0 ("": demo.npz)
    fit_seeds: int = 1  # fresh clones fitted each round, the best by select_episodes kept (> 1 needs warm = false):
    # clones of the same data differ by 100-700 in return between fit seeds (results/clone_fits_dagger_long_fits)
    select_episodes: int = 10  # episodes the fit_seeds candidates are ranked on ...
    select_seed: int = 54321  # ... from these random starts, not the evaluation's (eval_seed)
    bc: BCConfig = BCConfig(epochs=30, holdout=0.0, critic=False)  # cloning of each round

    def validate(self) -> None:
        if not self.demo:
            raise ConfigError("dagger.demo is empty: name the [[plan]] whose demonstration to copy")
        for name in ("subfolder", "data_from"):
            folder = getattr(self, name)
            if "/" in folder or folder in (".", ".."):
                raise ConfigError(f"dagger.{name} = '{folder}': one folder name inside the demonstration's folder "
                                  "(or '' for the folder itself)")
        if self.data_from and self.data_from == self.subfolder:
            raise ConfigError(f"dagger.data_from = '{self.data_from}' is the run's own subfolder: name another run's, "
                              "or leave it empty to start from the demonstrations")
        for name in ("iterations", "episodes", "steps", "label_draws", "eval_episodes", "eval_steps", "fit_seeds",
                     "select_episodes"):
            if getattr(self, name) < 1:
                raise ConfigError(f"dagger.{name} = {getattr(self, name)} is impossible: it must be >= 1")
        if self.fit_seeds > 1 and self.warm:
            raise ConfigError(f"dagger.fit_seeds = {self.fit_seeds} picks among fresh clones, but dagger.warm = true "
                              "continues one: set warm = false, or fit_seeds = 1")
        if self.eval_seed == self.select_seed and self.fit_seeds > 1:
            raise ConfigError("dagger.select_seed = dagger.eval_seed: the clones would be picked on the episodes "
                              "they are reported on; choose another select_seed")
        if not 0.0 <= self.beta <= 1.0:
            raise ConfigError(f"dagger.beta = {self.beta}: a probability in [0, 1]")
        if not 0.0 < self.beta_decay <= 1.0:
            raise ConfigError(f"dagger.beta_decay = {self.beta_decay}: a factor per round in (0, 1]")
        if not 0.0 < self.target:
            raise ConfigError(f"dagger.target = {self.target}: a share of the demonstrations' return, > 0")

    def beta_of(self, iteration: int) -> float:
        """The expert's share of the executed steps in round ``iteration``'s labelled episodes."""
        return self.beta * self.beta_decay**iteration


# ------------------------------------------------------------------------------------------------ the loop
@dataclasses.dataclass
class Round:
    """What one DAgger round reports (``dagger.json``)."""

    iteration: int
    data_steps: int  # transitions the clone was fitted on
    returns: list[float]  # the clone's evaluation returns
    labels: int = 0  # expert labels added after the evaluation (0 in the last round)
    label_sim_steps: int = 0  # simulator steps the labelling took
    eval_sim_steps: int = 0
    wall_s: float = 0.0
    train_mse: float | None = None  # the clone's action error on its training data
    own_mse: float | None = None  # ... on the labels of its own states, before refitting (None in the last round)
    label_returns: list[float] = dataclasses.field(default_factory=list)  # the labelled episodes' returns, executed
    fit_selection: list[float] = dataclasses.field(default_factory=list)  # with fit_seeds > 1: each candidate's
    # mean return on the selection episodes (the kept clone is the best)

    @property
    def mean_return(self) -> float:
        return float(np.mean(self.returns))


def aggregate(data: Demos, new: Demos) -> Demos:
    """D + new, each labelled episode its own segment."""
    return Demos(*(np.concatenate([a, b]) for a, b in zip(data, new)))


def segment_returns(data: Demos) -> list[float]:
    """The summed rewards of every segment (episode) of ``data``."""
    return [float(np.sum(data.rewards[start:stop])) for start, stop in segments(data.ends)]


def dagger_loop(data: Demos, options: DaggerOptions, goal: float, fit: Callable, evaluate: Callable, label: Callable,
                error: Callable, rounds: list[Round] | None = None, save: Callable | None = None,
                policy=None, select: Callable | None = None) -> list[Round]:
    """The loop of the module docstring around four functions: ``fit(data, previous, seed=None) -> policy``
    (``previous``: the last round's policy, None at first; ``seed``: the fit's, with ``fit_seeds`` > 1),
    ``evaluate(policy) -> (returns, simulator steps)``, ``label(policy, iteration) -> (Demos of learner states with
    expert labels, simulator steps)``, ``error(policy, data) -> action MSE``, and with ``fit_seeds`` > 1
    ``select(policy) -> mean return`` on the selection episodes; ``rounds`` already finished (a resumed run) are
    kept, ``data`` must include their labels and ``policy`` is their last clone (or None); ``save(data, rounds,
    policy)`` is called after every round. Stops at ``goal`` or after ``options.iterations`` labelling rounds (so
    at most iterations + 1 clones)."""
    rounds = list(rounds or [])
    while True:
        iteration = len(rounds)
        started = time.perf_counter()
        selection = []
        if options.fit_seeds > 1:
            candidates = [fit(data, None, options.bc.seed + k) for k in range(options.fit_seeds)]
            selection = [float(select(candidate)) for candidate in candidates]
            policy = candidates[int(np.argmax(selection))]
        else:
            policy = fit(data, policy if options.warm else None)
        returns, eval_steps = evaluate(policy)
        done = float(np.mean(returns)) >= goal or iteration >= options.iterations
        report = Round(iteration, len(data.rewards), [float(r) for r in returns], eval_sim_steps=int(eval_steps),
                       train_mse=float(error(policy, data)), fit_selection=selection)
        if not done:
            new, label_steps = label(policy, iteration)
            report.own_mse, report.label_returns = float(error(policy, new)), segment_returns(new)
            data = aggregate(data, new)
            report.labels, report.label_sim_steps = len(new.rewards), int(label_steps)
        report.wall_s = time.perf_counter() - started
        rounds.append(report)
        if save is not None:
            save(data, rounds, policy)
        if done:
            return rounds


# ------------------------------------------------------------------------------------------------ the pieces
def demo_folder(demos_output: str, name: str, env_name: str) -> Path:
    """The demonstration's folder, checked: it holds ``demo.npz`` and ``demo.json`` recorded in ``env_name`` by the
    MPC tracker (its labels must come from the same expert)."""
    folder = Path(demos_output) / name
    if not (folder / "demo.npz").is_file() or not (folder / "demo.json").is_file():
        raise ConfigError(f"dagger.demo = '{name}': no {folder}/demo.npz with its demo.json; record it first "
                          "(cheetah-jax demos CONFIG)")
    meta = json.loads((folder / "demo.json").read_text())
    if meta.get("env", {}).get("name") != env_name:
        raise ConfigError(f"dagger.demo = '{name}' was recorded in '{meta.get('env', {}).get('name')}', but "
                          f"demos.env = '{env_name}': copy a demonstration of the same env")
    if meta.get("tracker", {}).get("kind") != "mpc":
        raise ConfigError(f"dagger.demo = '{name}' was recorded by the '{meta.get('tracker', {}).get('kind')}' "
                          "tracker: DAgger's expert is the MPC (record it with demos.tracker = 'mpc')")
    return folder


@dataclasses.dataclass(frozen=True)
class Expert:
    """The MPC that recorded a demonstration, with the gains and targets it labels against (:func:`load_expert`)."""

    env: object  # the Brax env it plans and records in
    mpc: object  # its cheetah_jax.brax_bridge.mpc.MPCOptions
    gains: object  # tracking.Gains
    targets: object  # tracking.Targets
    torso_height: float
    draws: int = 1  # MPC re-plans averaged into each label (mpc.make_mpc_labeller)
    carry_plan: bool = True  # the residual plan carried from label to label (mpc.make_mpc_labeller)

    @property
    def sim_steps_per_label(self) -> int:
        return self.draws * self.mpc.samples * self.mpc.horizon * self.mpc.iterations + 1


def load_expert(cfg, index: int, meta: dict, expert_targets: Callable) -> Expert:
    """The expert of ``cfg.plans[index]``'s demonstration (its ``demo.json`` is ``meta``), averaging
    ``cfg.dagger.label_draws`` re-plans into each label."""
    from cheetah_jax.brax_bridge import tracking

    gains = cfg.controller.gains() if meta.get("controller") is None else tracking.Gains.make(**meta["controller"])
    return Expert(tracking.make_env(cfg.demos.env), cfg.mpc_for(index), gains,
                  expert_targets(cfg, index, meta.get("reference_start_step", 0)),
                  tracking.load_model(cfg.demos.env).torso_height, cfg.dagger.label_draws, cfg.dagger.carry_plan)


def prng_keys(seeds: list[int]):
    import jax
    import jax.numpy as jnp

    return jnp.stack([jax.random.PRNGKey(s) for s in seeds])


def make_labeller(expert: Expert, steps: int) -> Callable:
    """``labels(params, starts, mpc_seeds, beta) -> mpc.Labels`` (numpy, (episodes, steps, ...)): ``steps`` steps of
    the learner ``params`` (:func:`jax_policy`) from each start state, labelled by the expert, episode e's MPC noise
    drawn from PRNG seed ``mpc_seeds[e]``."""
    import jax

    from cheetah_jax.brax_bridge import mpc

    one = mpc.make_mpc_labeller(expert.env, expert.mpc, steps, expert.torso_height, policy_action, expert.draws,
                                expert.carry_plan)
    batched = jax.jit(jax.vmap(one, in_axes=(None, None, 0, 0, None, None)))

    def labels(params, starts, mpc_seeds: list[int], beta: float):
        out = batched(expert.gains, expert.targets, starts, prng_keys(mpc_seeds), params, beta)
        return jax.tree.map(np.asarray, out)

    return labels


def labelled_demos(out) -> Demos:
    """A labeller's episodes (:func:`make_labeller`) as transitions with the expert's labels as actions, each
    episode its own segment."""
    ends = np.zeros(out.rewards.shape, bool)
    ends[:, -1] = True
    return Demos(*(a.reshape((-1,) + a.shape[2:]).astype(np.float32) for a in
                   (out.obs, out.labels, out.rewards, out.next_obs)), ends.ravel())


def make_evaluator(env, steps: int, episodes: int, seed: int) -> Callable:
    """``rewards(params) -> (episodes, steps)``: the deterministic learner's closed-loop rewards from the env's
    random starts (``episodes`` resets split from PRNG seed ``seed``)."""
    import jax

    from cheetah_jax.brax_bridge import tracking

    closed_loop = tracking.make_policy_rollout(env, policy_action, steps)
    run_all = jax.jit(jax.vmap(lambda params, state: closed_loop(params, state).rewards, in_axes=(None, 0)))
    starts = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(seed), episodes))
    return lambda params: np.asarray(run_all(params, starts))


def make_fit(learner_cfg, bc_options: BCConfig, env_name: str, tensorboard_dir: Path) -> Callable:
    """``fit(data, previous=None, seed=None) -> (model, stats)``: a PPO policy of ``learner_cfg`` behaviour-cloned
    on ``data``, fresh with its VecNormalize set from ``data``, or ``previous`` cloned on with its statistics kept;
    ``seed`` replaces ``bc_options.seed`` (the order of the batches and the input noise; the network's initial
    weights follow the learner's ``run.seed``). With ``bc.holdout`` > 0 the last share of every segment is held
    out of the fit and measured after every epoch (and stopped on, with ``bc.patience``); the last fit's history
    (:func:`cheetah_jax.rl.bc.clone_ppo`) is kept as ``fit.history``."""
    import torch as th
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    from cheetah_jax.rl import bc, train
    from cheetah_jax.rl.vecenv import BraxVecEnv

    th.set_num_threads(learner_cfg.run.torch_threads)
    probe_env = BraxVecEnv(learner_cfg.run.num_envs, env_name=env_name)  # its spaces; it never steps

    def fit(data: Demos, previous=None, seed: int | None = None):
        options = bc_options if seed is None else dataclasses.replace(bc_options, seed=seed)
        set_random_seed(options.seed)
        train_part, held_out = bc.split_holdout(data, options.holdout) if options.holdout else (data, None)
        if previous is None:
            norm = learner_cfg.normalize
            stats = VecNormalize(probe_env, norm_obs=norm.obs, norm_reward=norm.reward, clip_obs=norm.clip_obs,
                                 gamma=learner_cfg.ppo.gamma)
            model = train.make_model(learner_cfg, stats, tensorboard_dir)
            bc.init_normalization(stats, train_part, options.var_floor)
        else:
            model, stats = previous
            if stats.venv is None:  # read back from its .pkl (a resumed warm run): SB3 can pickle it again only
                stats.set_venv(probe_env)  # once it has an env, so it gets the probe (which never steps)
        fit.history = bc.clone_ppo(model, stats, train_part, options, held_out)
        stats.training = False
        return model, stats

    fit.history = {}
    return fit


def action_error(policy, data: Demos) -> float:
    """The deterministic action's mean squared error against ``data``'s actions (the expert's labels)."""
    from cheetah_jax.rl import bc

    return bc.action_error(*policy, data)


def load_learner(options: DaggerOptions, env_name: str):
    from cheetah_jax.rl import train

    learner_cfg = train.load_train_config(options.train_config, [f"run.env='{env_name}'"])
    if learner_cfg.run.algo != "ppo":
        raise ConfigError(f"dagger.train_config = '{options.train_config}' trains {learner_cfg.run.algo}: "
                          "the DAgger learner is a PPO policy (run.algo = 'ppo')")
    return learner_cfg


def run_folder(cfg) -> Path:
    """Where ``cfg.dagger``'s run writes: the checked demonstration folder, or its ``subfolder``."""
    folder = demo_folder(cfg.demos.output, cfg.dagger.demo, cfg.demos.env)
    return folder / cfg.dagger.subfolder if cfg.dagger.subfolder else folder


def run(cfg, config_path: str, expert_targets: Callable) -> list[Round]:
    """DAgger for ``cfg.dagger`` (a :class:`cheetah_jax.brax_bridge.demos.DemosConfig` with a ``[dagger]`` table):
    the demonstration's plan, gains and MPC options from the demos config, the learner from ``train_config``.
    ``expert_targets(cfg, index, start_step)`` gives the targets the expert labels against
    (:func:`cheetah_jax.brax_bridge.demos.expert_targets`)."""
    import jax

    from cheetah_jax.io import atomic_write_bytes, provenance, write_json
    from cheetah_jax.rl.evaluate import load_policy

    options: DaggerOptions = cfg.dagger
    demo = demo_folder(cfg.demos.output, options.demo, cfg.demos.env)
    folder = run_folder(cfg)
    # D_0's file, checked before anything is made (a resumed run reads its own data: data_from's may be gone by then)
    start_data = None if (folder / LOG_FILE).is_file() else initial_data(demo, options)
    folder.mkdir(exist_ok=True)
    meta = json.loads((demo / "demo.json").read_text())
    goal = options.target * float(meta["return"])
    learner_cfg = load_learner(options, cfg.demos.env)
    expert = load_expert(cfg, [p.name for p in cfg.plans].index(options.demo), meta, expert_targets)
    resets = jax.jit(jax.vmap(expert.env.reset))
    fit = make_fit(learner_cfg, options.bc, cfg.demos.env, folder / "dagger_tb")
    labeller = make_labeller(expert, options.steps)
    rewards_of = make_evaluator(expert.env, options.eval_steps, options.eval_episodes, options.eval_seed)
    select_rewards = (make_evaluator(expert.env, options.eval_steps, options.select_episodes, options.select_seed)
                      if options.fit_seeds > 1 else None)

    def progress(message: str, started: float | None = None) -> float:
        """A line on what a round is doing (a round takes from minutes to most of an hour)."""
        took = "" if started is None else f" ({time.perf_counter() - started:.0f} s)"
        print(f"  {time.strftime('%H:%M:%S')} {message}{took}", flush=True)
        return time.perf_counter()

    def fit_reported(data: Demos, previous=None, seed: int | None = None):
        held_out = f", {options.bc.holdout:.0%} held out" if options.bc.holdout else ""
        started = progress(f"fitting a clone on {len(data.rewards)} steps{held_out} ({options.bc.epochs} epochs at "
                           f"most, fit seed {options.bc.seed if seed is None else seed}) ...")
        policy = fit(data, previous, seed)
        progress(f"fitted (epoch {epoch_kept(fit.history)} kept)", started)
        return policy

    def evaluate(policy):
        started = progress(f"evaluating: {options.eval_episodes} episodes of {options.eval_steps} steps ...")
        rewards = rewards_of(jax_policy(*policy))
        progress(f"mean return {rewards.sum(axis=1).mean():.1f}", started)
        return rewards.sum(axis=1), rewards.size

    def select(policy) -> float:
        mean = float(select_rewards(jax_policy(*policy)).sum(axis=1).mean())
        progress(f"selection episodes: mean return {mean:.1f}")
        return mean

    def label(policy, iteration: int):
        started = progress(f"labelling {options.episodes} episodes of {options.steps} steps with the MPC ...")
        seeds = [options.seed + 1000 * iteration + e for e in range(options.episodes)]
        out = labeller(jax_policy(*policy), resets(prng_keys(seeds)), [expert.mpc.seed + 7919 + s for s in seeds],
                       options.beta_of(iteration))
        new = labelled_demos(out)
        progress(f"{new.rewards.size} labels", started)
        return new, new.rewards.size * expert.sim_steps_per_label

    log = {"config_file": config_path, "options": dataclasses.asdict(options), "demo_return": float(meta["return"]),
           "goal": goal, "mpc": dataclasses.asdict(expert.mpc), "provenance": provenance()}
    rounds, data, last = [], None, None
    if (folder / LOG_FILE).is_file():
        previous = json.loads((folder / LOG_FILE).read_text())
        if recipe(previous["options"]) != recipe(log["options"]) or previous["mpc"] != log["mpc"]:
            raise ConfigError(f"{folder / LOG_FILE} holds a DAgger run with other options: delete it and "
                              f"{DATA_FILE} to start again")
        rounds = [Round(**{k: v for k, v in r.items() if k != "mean_return"}) for r in previous["rounds"]]
        if rounds and rounds[-1].labels == 0:
            if rounds[-1].mean_return >= goal or len(rounds) > options.iterations:
                print(f"{folder / LOG_FILE}: finished already ({len(rounds)} rounds)")
                return rounds
            rounds.pop()  # it stopped at the round limit, now raised: label the last clone's states after all
        log["provenance"] = previous["provenance"]
        data = load_data(folder / DATA_FILE)
        if options.warm and rounds:
            last = load_policy(folder / LAST_CLONE_FILE)
    if data is None:
        data = load_data(start_data)
    best = {"return": max((r.mean_return for r in rounds), default=-np.inf)}  # the committed policy's

    def save(data: Demos, done: list[Round], policy) -> None:
        model, stats = policy
        latest = done[-1]
        print(f"DAgger round {latest.iteration}: {latest.data_steps} steps -> clone returns {latest.mean_return:.1f} "
              f"(min {min(latest.returns):.1f}; goal {goal:.1f}; action MSE {latest.train_mse:.4f} on its data, "
              f"{latest.own_mse} on its own states), +{latest.labels} labels, {latest.wall_s:.0f} s", flush=True)
        if latest.mean_return > best["return"]:
            best["return"] = latest.mean_return
            save_policy(folder / POLICY_FILE, policy, atomic_write_bytes)
        if options.warm:
            save_policy(folder / LAST_CLONE_FILE, policy, atomic_write_bytes)
        save_data(folder / DATA_FILE, data, atomic_write_bytes)
        write_json(folder / LOG_FILE, {**log, "rounds": [{**dataclasses.asdict(r), "mean_return": r.mean_return}
                                                          for r in done],
                                       "best_return": best["return"], "policy": str(folder / POLICY_FILE)})

    return dagger_loop(data, options, goal, fit_reported, evaluate, label, action_error, rounds, save, last, select)


def initial_data(demo: Path, options: DaggerOptions) -> Path:
    """D_0's file: the demonstration's ``demo.npz``, or the ``dagger.npz`` of the run ``data_from`` names."""
    if not options.data_from:
        return demo / "demo.npz"
    path = demo / options.data_from / DATA_FILE
    if not path.is_file():
        raise ConfigError(f"dagger.data_from = '{options.data_from}': {path} does not exist; name a subfolder of "
                          f"{demo} that holds a DAgger run's {DATA_FILE}")
    return path


def recipe(options: dict) -> dict:
    """The options that make the data and clones (a resumed run must share them): all but when to stop. A run logged
    before an option existed (also one of ``bc``) ran with its default."""
    defaults = dataclasses.asdict(DaggerOptions())
    merged = {**defaults, **options, "bc": {**defaults["bc"], **options.get("bc", {})}}
    return {k: v for k, v in merged.items() if k not in ("iterations", "target")}
