"""Why a DAgger run falls short: its expert from the learner's starts, its clones' fit, its labels' noise.

For a run of ``cfg.dagger`` (its ``dagger.json``, ``dagger.npz`` and ``policy.zip``, finished or stopped),
``cheetah-jax demos CONFIG --dagger-check`` writes ``dagger_check.json`` beside them, one measurement at a time (a
check that stops resumes at the first one missing):

1. ``fits``: every round's clone refitted as a fresh clone is (on the first ``data_steps`` transitions of the
   aggregated data, in the order DAgger appended them), with its action MSE on that training data and on the
   labels of its own states (the round's ``labels`` transitions that follow: what the next round adds, before it
   is refitted on them); and a second clone fitted on the same data less the last ``HOLDOUT`` of every segment
   (``bc.split_holdout``), with its MSE on those held-out steps. A high training error is underfitting; held-out
   well above training is overfitting; own-states well above held-out is the distribution shift DAgger corrects.
   (A run's own ``dagger.json`` holds its clones' training and own-state errors too, also for ``warm`` clones,
   which these fresh refits are not.)
2. ``label_noise``: the best clone driving ``NOISE_EPISODES`` episodes of ``steps`` steps, labelled twice with
   different MPC noise seeds. With beta = 0 the learner alone acts, so both draws label the very same states: for
   independent draws a, b of one label, E|a - b|^2 = 2 Var(a), so half their MSE is the floor that a clone's MSE
   against any one draw cannot go below; the clone's MSE against the first draw is reported beside it.
3. ``best_clone``: the best clone's evaluation rewards, mean per window of ``WINDOW`` steps: where in the episode
   it falls behind.
4. ``expert``: the expert itself from the first ``EXPERT_EPISODES`` of the evaluation's random starts (seed
   ``eval_seed``; the labeller with beta = 1, so the expert's action is executed) for ``eval_steps`` steps: its
   returns, and per window. No clone of it can return more. (At 641 simulator steps a label, 4 episodes cost
   2.6 M steps.)
"""

from __future__ import annotations

import dataclasses
import json
from typing import Callable

import numpy as np

from cheetah_jax.config import ConfigError
from cheetah_jax.rl import dagger, dagger_run
from cheetah_jax.rl.bc import Demos, split_holdout

CHECK_FILE = "dagger_check.json"
HOLDOUT = 0.2  # share of every segment held out of the second fit
NOISE_EPISODES = 2  # learner episodes labelled twice for the label noise
WINDOW = 100  # steps per window of the per-window rewards
EXPERT_EPISODES = 4  # evaluation starts the expert itself is rolled out from


def prefix(data: Demos, steps: int) -> Demos:
    """The first ``steps`` transitions (a segment cut there ends there)."""
    part = Demos(*(a[:steps] for a in data))
    ends = part.ends.copy()
    ends[-1] = True
    return part._replace(ends=ends)


def window_means(rewards: np.ndarray, window: int) -> list[float]:
    """Mean reward per step in consecutive windows of ``window`` steps, over the episodes (rows)."""
    steps = rewards.shape[1] // window * window
    return rewards[:, :steps].reshape(rewards.shape[0], -1, window).mean(axis=(0, 2)).tolist()


def summary(returns: np.ndarray) -> dict:
    return {"returns": returns.tolist(), "mean": float(returns.mean()), "min": float(returns.min()),
            "std": float(returns.std())}


def fit_errors(data: Demos, rounds: list[dict], fit: Callable, error: Callable) -> list[dict]:
    """Measurement 1 of the module docstring, per round."""
    rows = []
    for r in rounds:
        seen = prefix(data, r["data_steps"])
        clone = fit(seen)
        row = {"iteration": r["iteration"], "data_steps": r["data_steps"], "train_mse": error(clone, seen)}
        if r["labels"]:
            row["own_mse"] = error(clone, Demos(*(a[r["data_steps"]:r["data_steps"] + r["labels"]] for a in data)))
        train, held_out = split_holdout(seen, HOLDOUT)
        split_clone = fit(train)
        row |= {"split_train_mse": error(split_clone, train), "held_out_mse": error(split_clone, held_out)}
        print(f"round {r['iteration']}: {row}", flush=True)
        rows.append(row)
    return rows


def run(cfg, config_path: str, expert_targets: Callable) -> dict:
    """The measurements of the module docstring for ``cfg.dagger``'s run, into its ``dagger_check.json``."""
    import jax

    from cheetah_jax.io import provenance, write_json
    from cheetah_jax.rl.evaluate import load_policy
    from cheetah_jax.rl.jax_policy import jax_policy

    options: dagger.DaggerOptions = cfg.dagger
    folder = dagger.run_folder(cfg)
    if not (folder / dagger_run.LOG_FILE).is_file() or not (folder / dagger_run.POLICY_FILE).is_file():
        raise ConfigError(f"{folder} holds no DAgger run ({dagger_run.LOG_FILE}, {dagger_run.POLICY_FILE}): run it "
                          f"first (cheetah-jax demos {config_path} --dagger)")
    log = json.loads((folder / dagger_run.LOG_FILE).read_text())
    if dagger.recipe(log["options"]) != dagger.recipe(dataclasses.asdict(options)):
        raise ConfigError(f"{folder / dagger_run.LOG_FILE} was run with other [dagger] options than {config_path}'s")
    path = folder / CHECK_FILE
    check = json.loads(path.read_text()) if path.is_file() else {"config_file": config_path,
                                                                  "provenance": provenance()}
    demo = dagger.demo_folder(cfg.demos.output, options.demo, cfg.demos.env)
    meta = json.loads((demo / "demo.json").read_text())
    expert = dagger.load_expert(cfg, [p.name for p in cfg.plans].index(options.demo), meta, expert_targets)
    best = load_policy(folder / dagger_run.POLICY_FILE)
    params = jax_policy(*best)
    resets = jax.jit(jax.vmap(expert.env.reset))

    def record(name: str, value) -> None:
        check[name] = value
        write_json(path, check)
        print(f"{path}: {name} written", flush=True)

    if "fits" not in check:
        fit = dagger.make_fit(dagger.load_learner(options, cfg.demos.env), options.bc, cfg.demos.env,
                              folder / "dagger_tb")
        record("fits", fit_errors(dagger_run.load_data(folder / dagger_run.DATA_FILE), log["rounds"], fit,
                                  dagger.action_error))
    if "best_clone" not in check:
        rewards = dagger.make_evaluator(expert.env, options.eval_steps, options.eval_episodes, options.eval_seed)(
            params)
        record("best_clone", {**summary(rewards.sum(axis=1)), "window": WINDOW,
                              "window_mean_reward": window_means(rewards, WINDOW)})
    if "label_noise" not in check:
        seeds = [options.seed + 10_000 + e for e in range(NOISE_EPISODES)]
        labeller = dagger.make_labeller(expert, options.steps)
        draws = [labeller(params, resets(dagger.prng_keys(seeds)), [offset + s for s in seeds], 0.0)
                 for offset in (expert.mpc.seed + 7919, expert.mpc.seed + 104_729)]
        first, second = (dagger.labelled_demos(d) for d in draws)
        squared = (first.actions - second.actions) ** 2
        between = float(np.mean(squared))
        record("label_noise", {"episodes": NOISE_EPISODES, "steps": options.steps,
                               "same_states": bool(np.array_equal(first.obs, second.obs)),
                               "mse_between_draws": between, "floor": between / 2,
                               "per_action_floor": (np.mean(squared, axis=0) / 2).tolist(),
                               "label_mean_square": float(np.mean(first.actions ** 2)),
                               "best_clone_mse": dagger.action_error(best, first)})
    if "expert" not in check:
        episodes = min(EXPERT_EPISODES, options.eval_episodes)
        starts = resets(jax.random.split(jax.random.PRNGKey(options.eval_seed), options.eval_episodes)[:episodes])
        seeds = [expert.mpc.seed + 7919 + options.eval_seed + e for e in range(episodes)]
        out = dagger.make_labeller(expert, options.eval_steps)(params, starts, seeds, 1.0)
        record("expert", {**summary(out.rewards.sum(axis=1)), "window": WINDOW,
                          "window_mean_reward": window_means(out.rewards, WINDOW),
                          "sim_steps": int(out.rewards.size * expert.sim_steps_per_label),
                          "demo_return": float(meta["return"]), "goal": float(log["goal"])})
    return check
