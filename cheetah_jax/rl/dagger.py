"""DAgger with the MPC tracker as the expert: a clone that has seen, and been corrected in, its own states.

A clone fitted to the expert's demonstrations only sees the expert's states; its small errors take it elsewhere,
where it has no data, and the errors compound (Ross et al. 2011). DAgger aggregates:

    D_0 = the demonstrations (s, a*(s)) of the MPC tracker (``demo.npz``)
    for i = 1, 2, ...:
        pi_i  = behaviour clone on D_{i-1}                                   (``bc.clone_ppo``, fresh PPO policy)
        R_i   = mean return of pi_i over ``eval_episodes`` episodes from the env's random starts
        stop when R_i >= target x R_demo (the demonstrations' mean return) or after ``iterations`` rounds
        D_i   = D_{i-1} + {(s, a*(s)) : s visited by pi_i}                   (``mpc.make_mpc_labeller``)

The expert label a*(s) is the MPC's first action re-planned from the learner's own state s, over the reference
window at the phase the state is nearest to (``mpc.nearest_phase``: the clone keeps no clock, so neither may the
expert), with the MPC options the demonstration was recorded with, against the demonstration's own reference
(``demos.expert_targets``: a plan's cycle, or the whole rollout of the policy a demonstration tracked). The learner's
episodes start from the env's random resets (seeds ``seed + 1000 i + e``), as the evaluation's (seed
``eval_seed``) and RL's do.

The learner runs inside the jitted labeller as a JAX port of the SB3 policy's deterministic action
(:mod:`cheetah_jax.rl.jax_policy`).

Outputs, in the demonstration's folder: ``policy.zip`` + ``policy.pkl`` (the best clone and its VecNormalize,
loadable by SB3 and ``cheetah-jax evaluate``), ``dagger.json`` (per round: data size, labels, the clone's returns,
wall time and simulator steps: labelling costs ``samples x horizon x iterations + 1`` env steps per label,
evaluation one per step) and ``dagger.npz`` (the aggregated data). Both are written after every round, so a run
that stops resumes at its next round (``dagger.json``'s options must match, but for ``iterations`` and ``target``:
a run that stopped at its round limit continues when the limit is raised).
"""

from __future__ import annotations

import dataclasses
import json
import pickle
import time
from pathlib import Path
from typing import Callable

import numpy as np

from cheetah_jax.config import ConfigError
from cheetah_jax.rl.bc import BCConfig, Demos
from cheetah_jax.rl.jax_policy import jax_policy, policy_action

POLICY_FILE, STATS_FILE, LOG_FILE, DATA_FILE = "policy.zip", "policy.pkl", "dagger.json", "dagger.npz"


@dataclasses.dataclass(frozen=True)
class DaggerOptions:
    demo: str = ""  # the demonstration (a [[plan]] name of the demos config) to copy; its folder gets the policy
    train_config: str = "configs/train_ppo.toml"  # the learner's algorithm (PPO), network and normaliser
    iterations: int = 4  # labelling rounds at most
    episodes: int = 4  # learner episodes labelled per round (vmapped)
    steps: int = 250  # steps of each labelled episode
    beta: float = 0.0  # probability that a labelled step executes the expert's action instead of the learner's
    eval_episodes: int = 10  # closed-loop episodes of each clone, from the env's random starts
    eval_steps: int = 1000  # steps of each evaluation episode (the env's episode length)
    eval_seed: int = 12345  # the evaluation envs' seed (the same for every round)
    target: float = 0.9  # stop once a clone returns this share of the demonstrations' mean return
    seed: int = 0  # labelling episodes' reset and MPC seeds
    bc: BCConfig = BCConfig(epochs=30, holdout=0.0, critic=False)  # cloning of each round

    def validate(self) -> None:
        if not self.demo:
            raise ConfigError("dagger.demo is empty: name the [[plan]] whose demonstration to copy")
        for name in ("iterations", "episodes", "steps", "eval_episodes", "eval_steps"):
            if getattr(self, name) < 1:
                raise ConfigError(f"dagger.{name} = {getattr(self, name)} is impossible: it must be >= 1")
        if not 0.0 <= self.beta <= 1.0:
            raise ConfigError(f"dagger.beta = {self.beta}: a probability in [0, 1]")
        if not 0.0 < self.target:
            raise ConfigError(f"dagger.target = {self.target}: a share of the demonstrations' return, > 0")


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

    @property
    def mean_return(self) -> float:
        return float(np.mean(self.returns))


def aggregate(data: Demos, new: Demos) -> Demos:
    """D + new, each labelled episode its own segment."""
    return Demos(*(np.concatenate([a, b]) for a, b in zip(data, new)))


def dagger_loop(data: Demos, options: DaggerOptions, goal: float, fit: Callable, evaluate: Callable, label: Callable,
                rounds: list[Round] | None = None, save: Callable | None = None) -> list[Round]:
    """The loop of the module docstring around three functions: ``fit(data) -> policy``, ``evaluate(policy) ->
    (returns, simulator steps)``, ``label(policy, iteration) -> (Demos of learner states with expert labels,
    simulator steps)``; ``rounds`` already finished (a resumed run) are kept and ``data`` must include their labels;
    ``save(data, rounds, policy)`` is called after every round. Stops at ``goal`` or after ``options.iterations``
    labelling rounds (so at most iterations + 1 clones)."""
    rounds = list(rounds or [])
    while True:
        iteration = len(rounds)
        started = time.perf_counter()
        policy = fit(data)
        returns, eval_steps = evaluate(policy)
        done = float(np.mean(returns)) >= goal or iteration >= options.iterations
        report = Round(iteration, len(data.rewards), [float(r) for r in returns], eval_sim_steps=int(eval_steps))
        if not done:
            new, label_steps = label(policy, iteration)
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


def run(cfg, config_path: str, expert_targets: Callable) -> list[Round]:
    """DAgger for ``cfg.dagger`` (a :class:`cheetah_jax.brax_bridge.demos.DemosConfig` with a ``[dagger]`` table):
    the demonstration's plan, gains and MPC options from the demos config, the learner from ``train_config``.
    ``expert_targets(cfg, index, start_step)`` gives the targets the expert labels against
    (:func:`cheetah_jax.brax_bridge.demos.expert_targets`)."""
    import jax
    import jax.numpy as jnp
    import torch as th
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    from cheetah_jax.brax_bridge import mpc, tracking
    from cheetah_jax.io import atomic_write_bytes, provenance, write_json
    from cheetah_jax.rl import bc, train
    from cheetah_jax.rl.vecenv import BraxVecEnv

    options: DaggerOptions = cfg.dagger
    folder = demo_folder(cfg.demos.output, options.demo, cfg.demos.env)
    index = [p.name for p in cfg.plans].index(options.demo)
    mpc_options = cfg.mpc_for(index)
    meta = json.loads((folder / "demo.json").read_text())
    goal = options.target * float(meta["return"])
    learner_cfg = train.load_train_config(options.train_config, [f"run.env='{cfg.demos.env}'"])
    if learner_cfg.run.algo != "ppo":
        raise ConfigError(f"dagger.train_config = '{options.train_config}' trains {learner_cfg.run.algo}: "
                          "the DAgger learner is a PPO policy (run.algo = 'ppo')")

    env = tracking.make_env(cfg.demos.env)
    model_kin = tracking.load_model(cfg.demos.env)
    gains = cfg.controller.gains() if meta.get("controller") is None else tracking.Gains.make(**meta["controller"])
    tgt = expert_targets(cfg, index, meta.get("reference_start_step", 0))
    resets = jax.jit(jax.vmap(env.reset))

    th.set_num_threads(learner_cfg.run.torch_threads)
    probe_env = BraxVecEnv(learner_cfg.run.num_envs, env_name=cfg.demos.env)  # its spaces; it never steps

    def fit(data: Demos):
        set_random_seed(options.bc.seed)
        stats = VecNormalize(probe_env, norm_obs=learner_cfg.normalize.obs, norm_reward=learner_cfg.normalize.reward,
                             clip_obs=learner_cfg.normalize.clip_obs, gamma=learner_cfg.ppo.gamma)
        model = train.make_model(learner_cfg, stats, folder / "dagger_tb")
        bc.init_normalization(stats, data, options.bc.var_floor)
        bc.clone_ppo(model, stats, data, options.bc)
        stats.training = False
        return model, stats

    labeller = jax.jit(jax.vmap(mpc.make_mpc_labeller(env, mpc_options, options.steps, model_kin.torso_height,
                                                      policy_action), in_axes=(None, None, 0, 0, None, None)))

    closed_loop = tracking.make_policy_rollout(env, policy_action, options.eval_steps)
    evaluate_all = jax.jit(jax.vmap(lambda params, state: closed_loop(params, state).rewards, in_axes=(None, 0)))
    eval_keys = jax.random.split(jax.random.PRNGKey(options.eval_seed), options.eval_episodes)

    def evaluate(policy):
        params = jax_policy(*policy)
        rewards = np.asarray(evaluate_all(params, resets(eval_keys)))
        return rewards.sum(axis=1), rewards.size

    def label(policy, iteration: int):
        params = jax_policy(*policy)
        seeds = [options.seed + 1000 * iteration + e for e in range(options.episodes)]
        starts = resets(jnp.stack([jax.random.PRNGKey(s) for s in seeds]))
        keys = jnp.stack([jax.random.PRNGKey(mpc_options.seed + 7919 + s) for s in seeds])
        out = jax.tree.map(np.asarray, labeller(gains, tgt, starts, keys, params, options.beta))
        ends = np.zeros(out.rewards.shape, bool)
        ends[:, -1] = True
        new = Demos(*(a.reshape((-1,) + a.shape[2:]).astype(np.float32) for a in
                      (out.obs, out.labels, out.rewards, out.next_obs)), ends.ravel())
        per_label = mpc_options.samples * mpc_options.horizon * mpc_options.iterations + 1
        return new, new.rewards.size * per_label

    log = {"config_file": config_path, "options": dataclasses.asdict(options), "demo_return": float(meta["return"]),
           "goal": goal, "mpc": dataclasses.asdict(mpc_options), "provenance": provenance()}
    rounds, data = [], _load(folder / "demo.npz")
    if (folder / LOG_FILE).is_file():
        previous = json.loads((folder / LOG_FILE).read_text())
        if _recipe(previous["options"]) != _recipe(log["options"]) or previous["mpc"] != log["mpc"]:
            raise ConfigError(f"{folder / LOG_FILE} holds a DAgger run with other options: delete it and "
                              f"{DATA_FILE} to start again")
        rounds = [Round(**{k: v for k, v in r.items() if k != "mean_return"}) for r in previous["rounds"]]
        if rounds and rounds[-1].labels == 0:
            if rounds[-1].mean_return >= goal or len(rounds) > options.iterations:
                print(f"{folder / LOG_FILE}: finished already ({len(rounds)} rounds)")
                return rounds
            rounds.pop()  # it stopped at the round limit, now raised: label the last clone's states after all
        log["provenance"] = previous["provenance"]
        data = _load(folder / DATA_FILE)
    best = {"return": max((r.mean_return for r in rounds), default=-np.inf)}  # the committed policy's

    def save(data: Demos, done: list[Round], policy) -> None:
        import io

        model, stats = policy
        last = done[-1]
        print(f"DAgger round {last.iteration}: {last.data_steps} steps -> clone returns {last.mean_return:.1f} "
              f"(min {min(last.returns):.1f}; goal {goal:.1f}), +{last.labels} labels, {last.wall_s:.0f} s", flush=True)
        if last.mean_return > best["return"]:
            best["return"] = last.mean_return
            buffer = io.BytesIO()
            model.save(buffer)
            atomic_write_bytes(folder / POLICY_FILE, buffer.getvalue())
            atomic_write_bytes(folder / STATS_FILE, pickle.dumps(stats))
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **data._asdict())
        atomic_write_bytes(folder / DATA_FILE, buffer.getvalue())
        write_json(folder / LOG_FILE, {**log, "rounds": [{**dataclasses.asdict(r), "mean_return": r.mean_return}
                                                          for r in done],
                                       "best_return": best["return"], "policy": str(folder / POLICY_FILE)})

    return dagger_loop(data, options, goal, fit, evaluate, label, rounds, save)


def _recipe(options: dict) -> dict:
    """The options that make the data and clones (a resumed run must share them): all but when to stop."""
    return {k: v for k, v in options.items() if k not in ("iterations", "target")}


def _load(path: Path) -> Demos:
    from cheetah_jax.rl.bc import load_demos

    if path.name == DATA_FILE:
        with np.load(path) as data:
            return Demos(*(data[f] for f in Demos._fields))
    return load_demos([path])
