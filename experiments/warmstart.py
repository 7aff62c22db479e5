"""The warm-start study: RL from scratch against RL warm-started from planned demonstrations.

Conditions (:data:`CONDITIONS`, ``warmstart.condition`` of each training config, see :mod:`cheetah_jax.rl.train`):
``scratch``; ``clone`` (behaviour-cloning initialisation only, the first study's "warm"); ``dapg`` (PPO: the clone
plus a decaying cloning term); ``rlpd`` (SAC: the clone plus critic pre-training and a demonstration share of
every batch); ``warmup`` (SAC: the clone, then critic-only updates on the clone's own data before joint ones, so
untrained critics cannot pull the actor off); ``imitate`` (RL from scratch plus a decaying reward for following the
plan's reference pose: no demonstrations, no tracker); ``rlpd_paper`` (SAC: RLPD as published, no clone, half of
every batch from the demonstrations, LayerNorm critics, more updates per step). A study entry lists the conditions that apply to its algorithm, so each piece's gain is measured
against the plain clone and against scratch. Runs saved before the conditions (condition "warm") read as ``clone``.

    cheetah-jax run configs/warmstart.toml                        # a new study in results/warmstart/<run-id>/
    cheetah-jax run configs/warmstart.toml --resume RUN_DIR       # continue it (finished runs are kept)

:func:`run` trains every ``[[studies]]`` entry (a training config) for each of its conditions and seeds, seed by
seed (so an unfinished study has whole seeds), ``experiment.workers`` runs at a time, each one cell of
:mod:`cheetah_jax.runner` training into ``RUN_DIR/runs/<run>/`` (:func:`cheetah_jax.rl.train.train`: a run resumes
from its checkpoint, a finished one is skipped) and evaluating it finally when it finishes (``final_eval.json``).
Checkpoints are not kept in git: a run whose checkpoint is not here (:func:`stale`: it stopped unfinished, or
finished without its final evaluation) runs again from step 0. :func:`report` then reads the finished runs'
``progress.json`` and ``final_eval.json`` and writes, per algorithm:

* learning curves: the mean over seeds of the deterministic evaluation return with its 95 % bootstrap interval
  (seeds resampled), ``curves_<algo>.png`` and ``curves.csv``. A warm curve is drawn at ``t + D``: the
  demonstrations' own recorded env steps ``D`` are added to its x axis (the steps the MPC tracker simulated in
  its rollouts to record them are reported beside it);
* ``R*``, the scratch condition's final return (mean over scratch seeds of the final evaluation in the run's
  env), and the steps at which a curve *holds* a threshold: the first evaluation that it and the next one reach;
* final returns with bootstrap intervals, and every run's last policy evaluated again in its Brax env and in
  Gymnasium MuJoCo ``HalfCheetah-v5``; the best run of each condition copied to ``best_<algo>_<condition>.zip/.pkl``;
* the goal for every warm condition: its (shifted) mean curve holds ``R*`` within a fifth of the scratch budget and
  its final return is at least the scratch one's. All numbers in ``summary.json``, the tables in ``README.md``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import logging
from pathlib import Path

import numpy as np

from cheetah_jax import experiments
from cheetah_jax.config import ConfigError, load_section
from cheetah_jax.io import atomic_write_bytes, atomic_write_text, provenance, write_json
from cheetah_jax.rl import bc
from cheetah_jax.rl.evaluate import SIMULATORS, load_policy, make_env, run_episodes
from cheetah_jax.rl.train import (POLICY_FILE, PROGRESS_FILE, STATS_FILE, Condition, TrainConfig, demo_meta,
                                   has_checkpoint, load_train_config, train)
from cheetah_jax.runner import Cell, cell_path, run_cells

REPORT_FILE = "README.md"
REPORT_SECTIONS = ("report",)  # read by the report alone (final evaluations are keyed by episodes and seed): a
                               # resumed study may change them
FINAL_EVAL_FILE = "final_eval.json"  # a run's final evaluation, written when it finishes
CONDITIONS = ("scratch", "clone", "dapg", "rlpd", "warmup", "rlpd_paper", "imitate")
LEGACY_CONDITIONS = {"warm": "clone"}  # progress.json of runs from before the conditions
FRACTIONS = (0.2, 0.4, 0.6, 0.8, 1.0)  # fractions of R* at which the mean curves are compared
HOLD = 2  # a threshold is reached when this many consecutive evaluations hold it
BOOTSTRAP_SAMPLES = 10_000
log = logging.getLogger("cheetah_jax.warmstart")


@dataclasses.dataclass(frozen=True)
class ExperimentSection(experiments.ExperimentSection):  # workers: training runs at once (one core each)
    kind: str = "warmstart"
    name: str = "warmstart"


@dataclasses.dataclass(frozen=True)
class StudySpec:
    config: str  # a training config, e.g. configs/train_ppo.toml
    conditions: tuple[Condition, ...] = ("scratch", "clone")  # those that apply to the config's algorithm
    seeds: tuple[int, ...] = (0, 1, 2)
    set: tuple[str, ...] = ()  # overrides of the training config


@dataclasses.dataclass(frozen=True)
class ReportSpec:
    episodes: int = 10  # final evaluation episodes per simulator
    seed: int = 2024  # final evaluation seed
    bootstrap_seed: int = 0  # resampling seed of the 95 % intervals
    scratch_from: str = ""  # a finished study whose scratch runs this report reads (development runs train none)


#: What ``--quick`` sets in every run unless a config's ``[quick] set`` says otherwise: a few thousand steps (minutes).
TINY_BUDGETS = ("run.total_timesteps=2000", "run.eval_every=1000", "run.checkpoint_every=1000", "run.num_envs=4",
                "run.eval_episodes=1", "run.max_episode_steps=100", "sac.learning_starts=100", "warmstart.bc.epochs=1",
                "warmstart.rlpd.critic_steps=100", "warmstart.warmup.steps=1000")


@dataclasses.dataclass(frozen=True)
class QuickSpec:
    set: tuple[str, ...] = TINY_BUDGETS  # overrides applied to every run by --quick, after each study's own
    seeds: tuple[int, ...] = (0,)  # the seeds --quick keeps
    episodes: int = 1  # final evaluation episodes with --quick


@dataclasses.dataclass(frozen=True)
class WarmstartConfig:
    experiment: ExperimentSection = ExperimentSection()
    studies: tuple[StudySpec, ...] = ()
    report: ReportSpec = ReportSpec()
    quick: QuickSpec = QuickSpec()

    def validate(self) -> None:
        if not self.studies:
            raise ConfigError("a warm-start study needs at least one [[studies]] entry (a training config)")
        if self.report.episodes < 1:
            raise ConfigError(f"report.episodes = {self.report.episodes} is impossible: it must be >= 1")
        if self.report.scratch_from and not (Path(self.report.scratch_from) / "runs").is_dir():
            raise ConfigError(f"report.scratch_from = '{self.report.scratch_from}' holds no runs/ folder: name a "
                              "finished study's directory, e.g. results/warmstart/20261215T120015Z")


def load(raw: dict, quick: bool) -> WarmstartConfig:
    cfg = load_section(WarmstartConfig, raw, "config")
    if quick:
        cfg = dataclasses.replace(
            cfg, report=dataclasses.replace(cfg.report, episodes=cfg.quick.episodes),
            studies=tuple(dataclasses.replace(s, seeds=cfg.quick.seeds, set=(*s.set, *cfg.quick.set))
                          for s in cfg.studies))
    train_configs(cfg, Path("RUN_DIR"))  # every training config is checked before anything runs
    return cfg


def planned_runs(cfg: WarmstartConfig, run_dir: Path) -> list[tuple[str, list[str]]]:
    """Every run of the study as (training config, overrides), seed by seed: all conditions of seed 0 first."""
    runs = []
    for seed in sorted({s for study in cfg.studies for s in study.seeds}):
        for study in cfg.studies:
            if seed in study.seeds:
                runs += [(study.config, [*study.set, f"run.seed={seed}", f"warmstart.condition='{condition}'",
                                         f"run.out_dir='{run_dir / 'runs'}'"]) for condition in study.conditions]
    return runs


def train_configs(cfg: WarmstartConfig, run_dir: Path) -> list[TrainConfig]:
    """The typed training config of every planned run (a bad override names its study)."""
    configs = []
    for config, overrides in planned_runs(cfg, run_dir):
        try:
            configs.append(load_train_config(config, overrides))
        except ConfigError as exc:
            raise ConfigError(f"studies '{config}' ({', '.join(overrides[-3:-1])}): {exc}") from None
    return configs


def finished(progress: dict) -> bool:
    return progress.get("timesteps", 0) >= progress["config"]["run"]["total_timesteps"]


def train_cell(run_dir: Path, cell: Cell) -> dict:
    """Worker side: train (or resume) one run of the study, then its final evaluation (``final_eval.json``, kept in
    git, so the report needs none of the checkpoints, which are not)."""
    train_cfg = load_train_config(cell.payload["config"], cell.payload["overrides"])
    progress = train(train_cfg)
    evaluate_final(train_cfg.run_dir, progress, **cell.payload["final_eval"])
    return {"status": "finished", "evaluations": len(progress["evaluations"])}


def stale(run_dir: Path) -> str | None:
    """Why the run in ``run_dir`` must start again from step 0 (None if it need not): its progress lacks the
    checkpoint that would continue it, or, finished, the final evaluation or checkpoint the report reads."""
    if not (run_dir / PROGRESS_FILE).is_file() or has_checkpoint(run_dir):
        return None
    progress = json.loads((run_dir / PROGRESS_FILE).read_text())
    if not finished(progress):
        return f"stopped at step {progress.get('timesteps', 0)} and its checkpoint is not here"
    if not (run_dir / FINAL_EVAL_FILE).is_file():
        return "finished, but neither its final evaluation nor its checkpoint is here"
    return None


def run(cfg: WarmstartConfig, run_dir: Path) -> int:
    cells = []
    final_eval = {"episodes": cfg.report.episodes, "seed": cfg.report.seed}
    for (config, overrides), train_cfg in zip(planned_runs(cfg, run_dir), train_configs(cfg, run_dir)):
        progress_file = train_cfg.run_dir / PROGRESS_FILE
        reason = stale(train_cfg.run_dir)
        if reason is not None:  # checkpoints are not in git: a run from another checkout may have lost its own
            log.warning("%s %s: it runs again from step 0", train_cfg.run_dir.name, reason)
            progress_file.unlink()
        if not (progress_file.is_file() and finished(json.loads(progress_file.read_text()))):
            cell_path(run_dir, train_cfg.run_dir.name).unlink(missing_ok=True)  # unfinished or failed: (re)run it
        cells.append(Cell(train_cfg.run_dir.name, {"config": config, "overrides": overrides,
                                                   "final_eval": final_eval}))
    results = run_cells(train_cell, cells, run_dir, workers=cfg.experiment.workers)
    failed = {key: r["error"] for key, r in results.items() if r["status"] == "error"}
    for key, error in failed.items():
        log.error("%s failed: %s (cells/%s.json has the traceback; --resume reruns it)", key, error, key)
    write_report(run_dir, cfg.report)
    return 1 if failed else 0


def report(cfg: WarmstartConfig, run_dir: Path) -> int:
    """The report of what has finished so far in ``run_dir`` (``cheetah-jax run CONFIG --resume RUN_DIR --report-only``),
    training nothing: a study still running elsewhere may be reported on."""
    write_report(run_dir, cfg.report)
    return 0


# ------------------------------------------------------------------------------------------------ report
def run_env(progress: dict) -> str:
    """The Brax env a run trained in (runs from before ``run.env`` trained in the stock ``halfcheetah``)."""
    return progress["config"]["run"].get("env", "halfcheetah")


def load_runs(runs_dir: Path) -> list[dict]:
    runs = []
    for path in sorted(runs_dir.glob(f"*/{PROGRESS_FILE}")):
        progress = json.loads(path.read_text())
        runs.append({"dir": path.parent, "algo": progress["config"]["run"]["algo"], "seed": progress["config"]["run"]["seed"],
                     "env": run_env(progress),
                     "condition": LEGACY_CONDITIONS.get(progress["condition"], progress["condition"]),
                     "finished": finished(progress), "progress": progress})
    return runs


def curve(runs: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """Evaluation steps shared by all runs and their returns (runs x steps)."""
    steps = sorted(set.intersection(*({e["timesteps"] for e in r["progress"]["evaluations"]} for r in runs)))
    returns = np.array([[next(e["mean_return"] for e in r["progress"]["evaluations"] if e["timesteps"] == s)
                         for s in steps] for r in runs])
    return np.array(steps), returns


def steps_to_hold(steps: np.ndarray, returns: np.ndarray, target: float, hold: int = HOLD) -> int | None:
    """The first step whose evaluation and the ``hold - 1`` after it all reach ``target`` (None if none)."""
    reached = np.asarray(returns) >= target
    for i in range(len(reached) - hold + 1):
        if reached[i:i + hold].all():
            return int(steps[i])
    return None


def bootstrap_mean_interval(values: np.ndarray, seed: int, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Percentile bootstrap interval of the mean over axis 0 (seeds), for every column (one seed: no spread)."""
    values = np.asarray(values, dtype=float)
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(values), size=(BOOTSTRAP_SAMPLES, len(values)))
    means = values[picks].mean(axis=1)
    tail = 100 * (1 - level) / 2
    return np.percentile(means, tail, axis=0), np.percentile(means, 100 - tail, axis=0)


def demo_cost(paths: list[str]) -> dict:
    """The demonstrations' recorded env steps, and the env steps their tracker simulated in its own rollouts."""
    steps, rollouts, returns = 0, 0, []
    for path in paths:
        demos = bc.load_demos([path])
        steps += len(demos.obs)
        returns += [float(demos.rewards[start:stop].sum()) for start, stop in bc.segments(demos.ends)]
        tracker = demo_meta(path).get("tracker", {})
        if tracker.get("kind") == "mpc":
            mpc = tracker["mpc"]
            rollouts += int(mpc["samples"] * mpc["horizon"] * mpc["iterations"] / mpc["replan"] * len(demos.obs))
    return {"files": paths, "env_steps": steps, "tracker_rollout_env_steps": rollouts,
            "mean_episode_return": float(np.mean(returns))}


def plot(algo: str, env: str, curves: dict, target: float, demo: dict | None, out: Path) -> None:
    import matplotlib.pyplot as plt

    from cheetah_jax.plots import save_figure

    fig, ax = plt.subplots(figsize=(7.5, 4.4), dpi=120)
    for condition, c in curves.items():
        line, = ax.plot(c["x"], c["mean"], label=f"{condition} ({c['seeds']} seeds)", lw=2)
        ax.fill_between(c["x"], c["low"], c["high"], color=line.get_color(), alpha=0.2)
    ax.axhline(target, color="grey", ls="--", lw=1, label=f"scratch final return R* = {target:.0f}")
    if demo is not None:
        ax.axhline(demo["mean_episode_return"], color="grey", ls=":", lw=1,
                   label=f"demonstration return {demo['mean_episode_return']:.0f}")
    shift = f"; warm curves start at the demonstrations' {demo['env_steps']} env steps" if demo else ""
    ax.set_xlabel(f"environment steps{shift}")
    ax.set_ylabel("evaluation return (1000 steps, deterministic)")
    ax.set_title(f"{algo.upper()} in {env}: warm starts vs scratch (mean over seeds, 95 % bootstrap interval)")
    ax.title.set_fontsize(9)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)  # the curves rise from the lower left
    fig.tight_layout()
    save_figure(fig, out)


def evaluate_final(run_dir: Path, progress: dict, episodes: int, seed: int) -> dict:
    """The run's last checkpoint evaluated in its Brax env and in MuJoCo, cached in ``final_eval.json``."""
    env = run_env(progress)
    key = {"timesteps": progress["timesteps"], "episodes": episodes, "seed": seed, "env": env}
    cache = run_dir / FINAL_EVAL_FILE
    cached = json.loads(cache.read_text()) if cache.is_file() else None
    if cached is not None and cached["key"] == key:
        return cached["results"]
    if not has_checkpoint(run_dir):
        raise ConfigError(f"{run_dir}: its {FINAL_EVAL_FILE} is for {cached['key'] if cached else 'nothing'}, the "
                          f"report needs {key}, and the checkpoint to evaluate is not here: rerun the study with "
                          f"the report's episodes and seed, or delete {run_dir / PROGRESS_FILE} to retrain the run")
    model, stats = load_policy(run_dir / POLICY_FILE)
    results = {sim: run_episodes(model, make_env(sim, episodes, env_name=env), stats, seed) for sim in SIMULATORS}
    write_json(cache, {"key": key, "results": results})
    return results


def transfer(final: dict) -> dict:
    """One policy's final evaluations compared: the ratio of its mean returns in its Brax env and in MuJoCo (the
    target of issue #14 is 0.9-1.1) and their difference in standard errors of the difference of the two means."""
    brax, mujoco = (np.asarray(final[sim]["returns"], dtype=float) for sim in SIMULATORS)
    error = np.sqrt(brax.var(ddof=1) / len(brax) + mujoco.var(ddof=1) / len(mujoco))
    return {"ratio": float(brax.mean() / mujoco.mean()),
            "difference_in_standard_errors": float((brax.mean() - mujoco.mean()) / error) if error > 0 else None}


def interval(values, seed: int) -> list[float]:
    low, high = bootstrap_mean_interval(np.asarray(values)[:, None], seed)
    return [float(low[0]), float(high[0])]


def summarise(algo: str, runs: list[dict], spec: ReportSpec, results: Path) -> dict | None:
    """One algorithm's curves, thresholds, final evaluations and goal (None without finished scratch runs)."""
    by_condition = {c: [r for r in runs if r["condition"] == c] for c in CONDITIONS}
    by_condition = {c: rs for c, rs in by_condition.items() if rs}
    if "scratch" not in by_condition:
        log.warning("%s: no finished scratch runs yet, no report", algo)
        return None
    scratch_steps = curve(by_condition["scratch"])[0]
    final_evals = {r["dir"].name: evaluate_final(r["dir"], r["progress"], spec.episodes, spec.seed) for r in runs}
    # R*: the scratch runs' final evaluation (10 episodes; a curve's last point averages 4 and can catch a bad start)
    target = float(np.mean([final_evals[r["dir"].name]["brax"]["mean_return"] for r in by_condition["scratch"]]))
    demo_files = sorted({p for r in runs for p in r["progress"].get("warm_start", {}).get("demos", [])})
    demo = demo_cost(demo_files) if demo_files else None
    out = {"env": runs[0]["env"], "scratch_final_return": target, "budget": int(scratch_steps[-1]),
           "demonstrations": demo, "conditions": {}}
    curves = {}
    for condition, condition_runs in by_condition.items():
        steps, returns = curve(condition_runs)
        cloned = all(r["progress"].get("warm_start") for r in condition_runs)  # scratch and imitate record none
        offset = demo["env_steps"] if cloned and demo is not None else 0
        low, high = bootstrap_mean_interval(returns, spec.bootstrap_seed)
        mean = returns.mean(axis=0)
        curves[condition] = {"x": steps + offset, "mean": mean, "low": low, "high": high, "seeds": len(returns)}
        per_run = []
        for r in condition_runs:
            evaluations = r["progress"]["evaluations"]
            run_steps = np.array([e["timesteps"] for e in evaluations]) + offset
            final = final_evals[r["dir"].name]
            log.info("%s: %s %.1f, mujoco %.1f", r["dir"].name, r["env"], final["brax"]["mean_return"],
                     final["mujoco"]["mean_return"])
            per_run.append({
                "run": r["dir"].name, "seed": r["seed"], "timesteps": evaluations[-1]["timesteps"],
                "final_return": final["brax"]["mean_return"], "last_curve_return": evaluations[-1]["mean_return"],
                "start_return": evaluations[0]["mean_return"] if evaluations[0]["timesteps"] == 0 else None,
                "lowest_return_in_first_fifth": min(e["mean_return"] for x, e in zip(run_steps, evaluations)
                                                    if x <= out["budget"] / 5),
                "steps_to_scratch_final": steps_to_hold(run_steps, [e["mean_return"] for e in evaluations], target),
                "wall_s": r["progress"]["wall_s"],
                "warm_start": {k: v for k, v in r["progress"].get("warm_start", {}).items() if k != "history"},
                **{f"{sim}_{k}": final[sim][k] for sim in SIMULATORS
                   for k in ("mean_return", "std_return", "mean_forward_speed")},
                "transfer": transfer(final),
            })
        best = max(per_run, key=lambda p: p["final_return"])
        if has_checkpoint(results / "runs" / best["run"]):
            for source, suffix in ((POLICY_FILE, ".zip"), (STATS_FILE, ".pkl")):
                atomic_write_bytes(results / f"best_{algo}_{condition}{suffix}",
                                   (results / "runs" / best["run"] / source).read_bytes())
        else:  # a run trained in another checkout: its best_* copy was written there
            log.warning("%s: the best %s run, %s, has no checkpoint here; best_%s_%s.* left as they are",
                        algo, condition, best["run"], algo, condition)
        finals = [p["final_return"] for p in per_run]
        out["conditions"][condition] = {
            "runs": per_run, "best_run": best["run"], "seeds": len(per_run), "demo_env_steps_offset": offset,
            "curve": [{"env_steps": int(x), "timesteps": int(s), "mean_return": float(m), "ci95": [float(a), float(b)]}
                      for x, s, m, a, b in zip(steps + offset, steps, mean, low, high)],
            "start_return_mean": (None if any(p["start_return"] is None for p in per_run)
                                  else float(np.mean([p["start_return"] for p in per_run]))),
            "lowest_return_in_first_fifth_mean": float(np.mean([p["lowest_return_in_first_fifth"] for p in per_run])),
            "final_return_mean": float(np.mean(finals)), "final_return_std": float(np.std(finals)),
            "final_return_ci95": interval(finals, spec.bootstrap_seed),
            "mean_curve_steps_to_scratch_final": steps_to_hold(steps + offset, mean, target),
            "mean_curve_steps_to": {f"{f:g}": steps_to_hold(steps + offset, mean, f * target) for f in FRACTIONS},
            **{f"{sim}_final_return_mean": float(np.mean([p[f"{sim}_mean_return"] for p in per_run]))
               for sim in SIMULATORS},
            **{f"{sim}_final_return_ci95": interval([p[f"{sim}_mean_return"] for p in per_run], spec.bootstrap_seed)
               for sim in SIMULATORS},
        }
    out["goal"] = {c: goal(out["conditions"], c, out["budget"]) for c in out["conditions"] if c != "scratch"}
    plot(algo, out["env"], curves, target, demo, results / f"curves_{algo}.png")
    return out


def _flat(config: dict, prefix: str = "") -> dict:
    return {k: v for key, value in config.items()
            for k, v in (_flat(value, f"{prefix}{key}.").items() if isinstance(value, dict) else [(prefix + key, value)])}


def borrowed_scratch(study: str, own: list[dict]) -> tuple[list[dict], dict]:
    """The finished scratch runs of ``study`` for the algorithms of ``own``, and where their training configs differ
    from ``own``'s (keys outside ``warmstart`` and ``run.out_dir``): the report names both."""
    algos = {r["algo"] for r in own}
    borrowed = [r for r in load_runs(Path(study) / "runs")
                if r["condition"] == "scratch" and r["finished"] and r["algo"] in algos]
    differences = {}
    for r in borrowed:
        mine = next((o for o in own if o["algo"] == r["algo"] and o["seed"] == r["seed"]), None)
        if mine is None:
            continue
        theirs, ours = _flat(r["progress"]["config"]), _flat(mine["progress"]["config"])
        differing = sorted(k for k in theirs.keys() | ours.keys() if not k.startswith("warmstart.")
                           and k != "run.out_dir" and theirs.get(k) != ours.get(k))
        differences[r["dir"].name] = {k: [theirs.get(k), ours.get(k)] for k in differing}
    return borrowed, differences


def write_report(results: Path, spec: ReportSpec) -> None:
    """Curves, thresholds, final returns and the best policies of the finished runs in ``results/runs`` (and the
    scratch runs of ``spec.scratch_from``)."""
    runs = load_runs(results / "runs")
    resolved = results / "config.json"
    source = json.loads(resolved.read_text()).get("source", "") if resolved.is_file() else ""
    summary = {"provenance": provenance(), "config": source, "eval_episodes": spec.episodes, "eval_seed": spec.seed,
               "unfinished_runs": {r["dir"].name: r["progress"].get("timesteps", 0) for r in runs if not r["finished"]}}
    if spec.scratch_from:
        borrowed, differences = borrowed_scratch(spec.scratch_from, runs)
        runs += borrowed
        summary["scratch_from"] = {"study": spec.scratch_from, "runs": [r["dir"].name for r in borrowed],
                                   "config_differences": differences}
    rows = []
    for algo in sorted({r["algo"] for r in runs}):
        algo_summary = summarise(algo, [r for r in runs if r["algo"] == algo and r["finished"]], spec, results)
        if algo_summary is None:
            continue
        summary[algo] = algo_summary
        for condition, c in algo_summary["conditions"].items():
            rows += [[algo, condition, p["timesteps"], p["env_steps"], p["mean_return"], *p["ci95"], c["seeds"]]
                     for p in c["curve"]]
    text = io.StringIO()
    csv.writer(text).writerows([["algo", "condition", "timesteps", "env_steps_with_demos", "mean_return",
                                 "ci95_low", "ci95_high", "seeds"], *rows])
    atomic_write_text(results / "curves.csv", text.getvalue())
    write_json(results / "summary.json", summary)
    notes = results / "notes.md"
    atomic_write_text(results / REPORT_FILE, readme(summary, notes.read_text() if notes.is_file() else ""))


def goal(conditions: dict, condition: str, budget: int) -> dict:
    """The issue's goal for a warm ``condition``: its mean curve (demonstration steps included) holds R* within a
    fifth of the scratch budget, and its final return is at least the scratch one's."""
    warm, scratch = conditions[condition], conditions["scratch"]
    steps = warm["mean_curve_steps_to_scratch_final"]
    fast = steps is not None and steps <= budget / 5
    as_high = warm["final_return_mean"] >= scratch["final_return_mean"]
    return {"budget": budget, "fifth_of_budget": budget / 5, "warm_steps_to_scratch_final": steps,
            "reached_in_a_fifth": fast, "ends_at_least_as_high": as_high, "met": fast and as_high,
            "final_return_difference": warm["final_return_mean"] - scratch["final_return_mean"]}


def goal_line(condition: str, g: dict) -> str:
    return (f"Goal for `{condition}` (its mean curve, demonstration steps included, holds R* within "
            f"{g['fifth_of_budget']:.0f} env steps, a fifth of {g['budget']}, and it ends at least as high): "
            f"**{'met' if g['met'] else 'missed'}**. It holds R* from {_fmt(g['warm_steps_to_scratch_final'])} "
            f"steps; its final return is {g['final_return_difference']:+.0f} against scratch.")


def _fmt(value, spec=".0f") -> str:
    """``value`` formatted, "-" for None, and without the sign of a negative number that rounds to zero."""
    if value is None:
        return "-"
    text = format(value, spec)
    return text[1:] if text.startswith("-") and not text.strip("-0.") else text


def _transfer_text(t: dict) -> str:
    return f"{t['ratio']:.2f} ({_fmt(t['difference_in_standard_errors'], '+.1f')})"


def _ci(values) -> str:
    return f"[{values[0]:.0f}, {values[1]:.0f}]"


def readme(summary: dict, notes: str) -> str:
    """The study's results as Markdown tables (every number from summary.json), after the hand-written notes."""
    lines = ["# Warm start from planned demonstrations vs RL from scratch", "",
             f"Generated by `cheetah-jax run {summary.get('config') or 'CONFIG'}` (its report step) from the finished "
             "runs in `runs/` (training configs in `configs/train_*.toml`). Learning-curve returns: deterministic "
             "policy, 4 parallel episodes of 1000 steps, fixed seed; intervals: 95 % bootstrap over seeds. A "
             f"threshold is reached when {HOLD} consecutive evaluations hold it. Final evaluation: "
             f"{summary['eval_episodes']} episodes per simulator, seed {summary['eval_seed']}.", "", notes, ""]
    if "scratch_from" in summary:
        borrowed = summary["scratch_from"]
        differing = sorted({k for d in borrowed["config_differences"].values() for k in d})
        lines += [f"Scratch runs read from `{borrowed['study']}` (not trained here): "
                  + ", ".join(f"`{r}`" for r in borrowed["runs"]) + ". Their training configs differ from this "
                  "study's runs of the same seed in " + (", ".join(f"`{k}`" for k in differing) or "nothing")
                  + " (beside `warmstart.*` and `run.out_dir`): the details are in `summary.json`.", ""]
    if summary["unfinished_runs"]:
        lines += ["Unfinished runs (not in the tables; env steps so far): " + ", ".join(
            f"`{k}` {v}" for k, v in summary["unfinished_runs"].items()), ""]
    for algo in [k for k in summary if isinstance(summary[k], dict) and "conditions" in summary[k]]:
        s, env = summary[algo], summary[algo]["env"]
        demo = s["demonstrations"]
        lines += [f"## {algo.upper()} in `{env}`", "", f"![curves](curves_{algo}.png)", "",
                  f"Scratch final return R* = {s['scratch_final_return']:.0f} (mean over the scratch seeds of the final "
                  f"evaluation in `{env}` at {s['budget']} steps). Final returns below are those final evaluations; "
                  f"the curves' last points (4 episodes) are in the column 'last curve point'."]
        if demo:
            lines += [f"Demonstrations: {', '.join(f'`{f}`' for f in demo['files'])}, mean episode return "
                      f"{demo['mean_episode_return']:.0f}, {demo['env_steps']} recorded env steps (added to the warm "
                      f"curves' x axis); their tracker simulated {demo['tracker_rollout_env_steps']} env steps more "
                      f"in its planning rollouts."]
        lines.append("")
        lines += [line for condition, g in s["goal"].items() for line in (goal_line(condition, g), "")]
        lines += [f"Per run: the return at step 0 (for a warm run, its clone before any RL), the lowest one in the "
                  f"first {s['budget'] / 5:.0f} steps (a fifth of the budget, the goal's window), the last curve "
                  "point and the final evaluations.", "",
                  f"| run | env steps | wall s | at step 0 | lowest in first fifth | last curve point | steps to R* | "
                  f"`{env}` final return (speed m/s) | MuJoCo HalfCheetah-v5 return (speed m/s) | "
                  "ratio (difference in SE) | BC held-out action MSE before -> after |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for condition, c in s["conditions"].items():
            for r in c["runs"]:
                ws = r["warm_start"]
                bc_text = (f"{ws['held_out_action_mse_before']:.4f} -> {ws['held_out_action_mse_after']:.4f}"
                           if "held_out_action_mse_before" in ws else "-")
                lines.append(
                    f"| {r['run']} | {r['timesteps']} | {r['wall_s']:.0f} | {_fmt(r['start_return'])} | "
                    f"{_fmt(r['lowest_return_in_first_fifth'])} | {r['last_curve_return']:.0f} | "
                    f"{_fmt(r['steps_to_scratch_final'])} | {r['brax_mean_return']:.0f} ± {r['brax_std_return']:.0f} "
                    f"({r['brax_mean_forward_speed']:.2f}) | {r['mujoco_mean_return']:.0f} ± "
                    f"{r['mujoco_std_return']:.0f} ({r['mujoco_mean_forward_speed']:.2f}) | "
                    f"{_transfer_text(r['transfer'])} | {bc_text} |")
        runs = [r for c in s["conditions"].values() for r in c["runs"]]
        outside = [r for r in runs if abs(r["transfer"]["ratio"] - 1) > 0.1]
        lines += ["", f"Transfer: {len(runs) - len(outside)} of {len(runs)} runs' `{env}` final returns are within 10 % "
                  "of MuJoCo's (column 'ratio'; its difference in standard errors of the two "
                  f"{summary['eval_episodes']}-episode means in brackets)" + (
                      "; outside: " + ", ".join(f"`{r['run']}` {_transfer_text(r['transfer'])}" for r in outside)
                      if outside else "") + "."]
        lines += ["", f"| condition | seeds | at step 0: mean | lowest in first fifth: mean | `{env}` final return: "
                  "mean [95 % CI] | mean curve holds R* from | MuJoCo final: mean [95 % CI] | best run |",
                  "|---|---:|---:|---:|---:|---:|---:|---|"]
        for condition, c in s["conditions"].items():
            lines.append(f"| {condition} | {c['seeds']} | {_fmt(c['start_return_mean'])} | "
                         f"{_fmt(c['lowest_return_in_first_fifth_mean'])} | "
                         f"{c['final_return_mean']:.0f} {_ci(c['final_return_ci95'])} | "
                         f"{_fmt(c['mean_curve_steps_to_scratch_final'])} | {c['mujoco_final_return_mean']:.0f} "
                         f"{_ci(c['mujoco_final_return_ci95'])} | `{c['best_run']}` -> "
                         f"`best_{algo}_{condition}.zip/.pkl` |")
        lines += ["", "Env steps (demonstrations included) from which the mean curve holds a fraction of R*:", "",
                  "| condition | " + " | ".join(f"{f:.0%} ({f * s['scratch_final_return']:.0f})" for f in FRACTIONS)
                  + " |", "|---|" + "---:|" * len(FRACTIONS)]
        for condition, c in s["conditions"].items():
            lines.append(f"| {condition} | " + " | ".join(_fmt(c["mean_curve_steps_to"][f"{f:g}"]) for f in FRACTIONS)
                         + " |")
        lines.append("")
    return "\n".join(lines) + "\n"
