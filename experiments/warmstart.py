"""The warm-start study: RL from scratch against RL warm-started from planned demonstrations.

Conditions (:data:`CONDITIONS`, ``warmstart.condition`` of each training config, see :mod:`cheetah_jax.rl.train`):
``scratch``; ``clone`` (behaviour-cloning initialisation only, the first study's "warm"); ``dapg`` (PPO: the clone
plus a decaying cloning term); ``rlpd`` (SAC: the clone plus critic pre-training and a demonstration share of
every batch). A study entry lists the conditions that apply to its algorithm, so each piece's gain is measured
against the plain clone and against scratch. Runs saved before the conditions (condition "warm") read as ``clone``.

    cheetah-jax run configs/warmstart.toml                        # a new study in results/warmstart/<run-id>/
    cheetah-jax run configs/warmstart.toml --resume RUN_DIR       # continue it (finished runs are kept)

:func:`run` trains every ``[[studies]]`` entry (a training config) for each of its conditions and seeds, one run
after another, into ``RUN_DIR/runs/`` (:func:`cheetah_jax.rl.train.train`; a run resumes from its checkpoint, a
finished one is skipped), then :func:`report` reads every ``RUN_DIR/runs/*/progress.json`` and writes, per algorithm:
learning curves (mean and std over seeds of the deterministic evaluation return against env steps) as
``curves_<algo>.png`` and ``curves.csv``; the scratch final return ``R*`` (mean over scratch seeds of the
last evaluation); for every run the first evaluated step with return >= ``R*``; final returns; both
conditions' final policies evaluated again in Brax and in Gymnasium MuJoCo ``HalfCheetah-v5``; the best
run of each condition copied to ``best_<algo>_<condition>.zip`` / ``.pkl``; all in ``summary.json``, with the
tables in ``README.md``; the goal is judged for every warm condition against scratch.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import logging
from pathlib import Path
import numpy as np

from cheetah_jax.config import ConfigError, load_section
from cheetah_jax.io import atomic_write_bytes, atomic_write_text, provenance, write_json
from cheetah_jax.rl import bc
from cheetah_jax.rl.evaluate import SIMULATORS, load_policy, make_env, run_episodes
from cheetah_jax.rl.train import (POLICY_FILE, PROGRESS_FILE, STATS_FILE, Condition, TrainConfig, load_train_config,
                                   train)

REPORT_FILE = "README.md"
CONDITIONS = ("scratch", "clone", "dapg", "rlpd")
LEGACY_CONDITIONS = {"warm": "clone"}  # progress.json of runs from before the conditions
FRACTIONS = (0.2, 0.4, 0.6, 0.8, 1.0)  # fractions of R* at which the mean curves are compared
log = logging.getLogger("cheetah_jax.warmstart")


@dataclasses.dataclass(frozen=True)
class ExperimentSection:
    kind: str = "warmstart"
    name: str = "warmstart"  # results/<name>/<run-id>/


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


@dataclasses.dataclass(frozen=True)
class QuickSpec:
    set: tuple[str, ...] = ()  # overrides applied to every run by --quick (tiny budgets)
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


def load(raw: dict, quick: bool) -> WarmstartConfig:
    cfg = load_section(WarmstartConfig, raw, "config")
    if quick:
        cfg = dataclasses.replace(
            cfg, report=dataclasses.replace(cfg.report, episodes=cfg.quick.episodes),
            studies=tuple(dataclasses.replace(s, seeds=cfg.quick.seeds, set=(*s.set, *cfg.quick.set))
                          for s in cfg.studies))
    train_configs(cfg, Path("RUN_DIR"))  # every training config is checked before anything runs
    return cfg


def train_configs(cfg: WarmstartConfig, run_dir: Path) -> list[TrainConfig]:
    """Every run of the study: each study's config for each condition and seed, trained into ``run_dir/runs``."""
    configs = []
    for study in cfg.studies:
        for condition in study.conditions:
            for seed in study.seeds:
                overrides = [*study.set, f"run.seed={seed}", f"warmstart.condition='{condition}'",
                             f"run.out_dir='{run_dir / 'runs'}'"]
                try:
                    configs.append(load_train_config(study.config, overrides))
                except ConfigError as exc:
                    raise ConfigError(f"studies '{study.config}' ({condition}, seed {seed}): {exc}") from None
    return configs


def finished(train_cfg: TrainConfig) -> bool:
    progress = train_cfg.run_dir / PROGRESS_FILE
    return progress.is_file() and json.loads(progress.read_text())["timesteps"] >= train_cfg.run.total_timesteps


def run(cfg: WarmstartConfig, run_dir: Path) -> int:
    for train_cfg in train_configs(cfg, run_dir):
        if finished(train_cfg):
            log.info("%s: finished, kept", train_cfg.run_dir.name)
            continue
        train(train_cfg)
    report(run_dir, cfg.report.episodes, cfg.report.seed)
    return 0


def load_runs(runs_dir: Path) -> list[dict]:
    runs = []
    for path in sorted(runs_dir.glob(f"*/{PROGRESS_FILE}")):
        progress = json.loads(path.read_text())
        runs.append({"dir": path.parent, "algo": progress["config"]["run"]["algo"], "seed": progress["config"]["run"]["seed"],
                     "condition": LEGACY_CONDITIONS.get(progress["condition"], progress["condition"]),
                     "progress": progress})
    return runs


def curve(runs: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """Evaluation steps shared by all runs and their returns (runs x steps)."""
    steps = sorted(set.intersection(*({e["timesteps"] for e in r["progress"]["evaluations"]} for r in runs)))
    returns = np.array([[next(e["mean_return"] for e in r["progress"]["evaluations"] if e["timesteps"] == s)
                         for s in steps] for r in runs])
    return np.array(steps), returns


def steps_to_reach(evaluations: list[dict], target: float) -> int | None:
    return next((e["timesteps"] for e in evaluations if e["mean_return"] >= target), None)


def demo_return(runs: list[dict]) -> float | None:
    """Mean episode return of the demonstrations the warm runs cloned (None without warm runs)."""
    paths = sorted({p for r in runs for p in r["progress"].get("warm_start", {}).get("demos", [])})
    if not paths:
        return None
    demos = bc.load_demos(paths)
    return float(np.mean([demos.rewards[start:stop].sum() for start, stop in bc.segments(demos.ends)]))


def plot(algo: str, curves: dict, target: float, demo: float | None, out: Path) -> None:
    import matplotlib.pyplot as plt

    from cheetah_jax.plots import save_figure

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    for condition, (steps, returns) in curves.items():
        mean, std = returns.mean(axis=0), returns.std(axis=0)
        line, = ax.plot(steps, mean, label=f"{condition} ({len(returns)} seeds)", lw=2)
        ax.fill_between(steps, mean - std, mean + std, color=line.get_color(), alpha=0.2)
    ax.axhline(target, color="grey", ls="--", lw=1, label=f"scratch final return {target:.0f}")
    if demo is not None:
        ax.axhline(demo, color="grey", ls=":", lw=1, label=f"demonstration return {demo:.0f}")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("evaluation return (1000 steps, deterministic)")
    ax.set_title(f"{algo.upper()} on the Brax half-cheetah: warm starts vs scratch (mean ± std over seeds)")
    ax.title.set_fontsize(9)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    save_figure(fig, out)


def evaluate_final(run_dir: Path, episodes: int, seed: int) -> dict:
    """Both simulators' evaluation of the run's last checkpoint, cached in ``final_eval.json``."""
    key = {"timesteps": json.loads((run_dir / PROGRESS_FILE).read_text())["timesteps"], "episodes": episodes,
           "seed": seed}
    cache = run_dir / "final_eval.json"
    cached = json.loads(cache.read_text()) if cache.is_file() else None
    if cached is not None and cached["key"] == key:
        return cached["results"]
    model, stats = load_policy(run_dir / POLICY_FILE)
    results = {sim: run_episodes(model, make_env(sim, episodes), stats, seed) for sim in SIMULATORS}
    write_json(cache, {"key": key, "results": results})
    return results


def report(results: Path, episodes: int, seed: int) -> None:
    """Curves, steps-to-target, final returns and the best policies of the runs in ``results/runs``."""
    runs = load_runs(results / "runs")
    summary, rows = {"provenance": provenance(), "eval_episodes": episodes, "eval_seed": seed}, []
    for algo in sorted({r["algo"] for r in runs}):
        by_condition = {c: [r for r in runs if r["algo"] == algo and r["condition"] == c] for c in CONDITIONS}
        by_condition = {c: rs for c, rs in by_condition.items() if rs}
        curves = {c: curve(rs) for c, rs in by_condition.items()}
        if "scratch" not in curves:
            log.warning("%s: no scratch runs yet, skipped", algo)
            continue
        target = float(curves["scratch"][1][:, -1].mean())
        demo = demo_return([r for c, rs in by_condition.items() if c != "scratch" for r in rs])
        algo_summary = {"scratch_final_return": target, "demonstration_return": demo, "conditions": {}}
        for condition, condition_runs in by_condition.items():
            steps, returns = curves[condition]
            for s, mean, std in zip(steps, returns.mean(axis=0), returns.std(axis=0)):
                rows.append([algo, condition, int(s), float(mean), float(std), len(returns)])
            per_run = []
            for r in condition_runs:
                evaluations = r["progress"]["evaluations"]
                final = evaluate_final(r["dir"], episodes, seed)
                log.info("%s: brax %.1f, mujoco %.1f", r["dir"].name, final["brax"]["mean_return"],
                             final["mujoco"]["mean_return"])
                per_run.append({
                    "run": r["dir"].name, "seed": r["seed"], "timesteps": evaluations[-1]["timesteps"],
                    "final_eval_return": evaluations[-1]["mean_return"],
                    "steps_to_scratch_final": steps_to_reach(evaluations, target),
                    "wall_s": r["progress"]["wall_s"],
                    "warm_start": {k: v for k, v in r["progress"].get("warm_start", {}).items() if k != "history"},
                    **{f"{sim}_{k}": final[sim][k] for sim in SIMULATORS
                       for k in ("mean_return", "std_return", "mean_forward_speed")},
                })
            best = max(per_run, key=lambda p: p["final_eval_return"])
            for source, suffix in ((POLICY_FILE, ".zip"), (STATS_FILE, ".pkl")):
                data = (results / "runs" / best["run"] / source).read_bytes()
                atomic_write_bytes(results / f"best_{algo}_{condition}{suffix}", data)
            finals = np.array([p["final_eval_return"] for p in per_run])
            mean_curve = [{"timesteps": int(s), "mean_return": float(m)} for s, m in zip(steps, returns.mean(axis=0))]
            algo_summary["conditions"][condition] = {
                "runs": per_run, "best_run": best["run"],
                "final_return_mean": float(finals.mean()), "final_return_std": float(finals.std()),
                "mean_curve_steps_to_scratch_final": steps_to_reach(mean_curve, target),
                "mean_curve_steps_to": {f"{f:g}": steps_to_reach(mean_curve, f * target) for f in FRACTIONS},
                **{f"{sim}_final_return_mean": float(np.mean([p[f"{sim}_mean_return"] for p in per_run]))
                   for sim in SIMULATORS},
            }
        algo_summary["goal"] = {c: goal(algo_summary["conditions"], c, int(curves["scratch"][0][-1]))
                                for c in algo_summary["conditions"] if c != "scratch"}
        summary[algo] = algo_summary
        plot(algo, curves, target, demo, results / f"curves_{algo}.png")
    text = io.StringIO()
    csv.writer(text).writerows([["algo", "condition", "timesteps", "mean_return", "std_return", "seeds"], *rows])
    atomic_write_text(results / "curves.csv", text.getvalue())
    write_json(results / "summary.json", summary)
    notes = results / "notes.md"
    atomic_write_text(results / "README.md", readme(summary, notes.read_text() if notes.is_file() else ""))


def goal(conditions: dict, condition: str, budget: int) -> dict:
    """The issue's goal for a warm ``condition``: its mean curve reaches R* within a fifth of the scratch budget,
    and it ends higher than scratch."""
    warm, scratch = conditions[condition], conditions["scratch"]
    steps = warm["mean_curve_steps_to_scratch_final"]
    fast = steps is not None and steps <= budget / 5
    higher = warm["final_return_mean"] > scratch["final_return_mean"]
    return {"budget": budget, "fifth_of_budget": budget / 5, "warm_steps_to_scratch_final": steps,
            "reached_in_a_fifth": fast, "ends_higher": higher, "met": fast and higher}


def goal_line(condition: str, g: dict) -> str:
    return (f"Goal for `{condition}` (its mean curve reaches R* within {g['fifth_of_budget']:.0f} steps, a fifth of "
            f"{g['budget']}, and ends higher): **{'met' if g['met'] else 'missed'}**. Its mean curve reaches R* at "
            f"{_fmt(g['warm_steps_to_scratch_final'])} steps; it ends higher: {'yes' if g['ends_higher'] else 'no'}.")


def _fmt(value, spec=".0f") -> str:
    return "-" if value is None else format(value, spec)


def readme(summary: dict, notes: str) -> str:
    """The study's results as Markdown tables (every number from summary.json), after the hand-written notes."""
    lines = ["# Warm start from planned demonstrations vs RL from scratch (Brax half-cheetah)", "",
             "Generated by `cheetah-jax run configs/warmstart.toml` (its report step) from the runs in `runs/` "
             "(training configs in `configs/train_*.toml`). Learning-curve returns: deterministic policy, "
             f"4 parallel episodes of 1000 steps, fixed seed. Final evaluation: {summary['eval_episodes']} "
             f"episodes per simulator, seed {summary['eval_seed']}.", "", notes, ""]
    for algo in [k for k in summary if isinstance(summary[k], dict) and "conditions" in summary[k]]:
        s = summary[algo]
        lines += [f"## {algo.upper()}", "", f"![curves](curves_{algo}.png)", "",
                  f"Scratch final return R* = {s['scratch_final_return']:.0f} (mean of the scratch seeds' last "
                  f"evaluation); demonstrations' mean episode return: {_fmt(s['demonstration_return'])}.", ""]
        lines += [line for condition, g in s["goal"].items() for line in (goal_line(condition, g), "")]
        lines += ["| run | env steps | wall s | final eval return | steps to R* | Brax return (speed m/s) | "
                  "MuJoCo HalfCheetah-v5 return (speed m/s) | BC held-out action MSE before -> after |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|"]
        for condition, c in s["conditions"].items():
            for r in c["runs"]:
                ws = r["warm_start"]
                bc_text = (f"{ws['held_out_action_mse_before']:.4f} -> {ws['held_out_action_mse_after']:.4f}"
                           if ws else "-")
                lines.append(
                    f"| {r['run']} | {r['timesteps']} | {r['wall_s']:.0f} | {r['final_eval_return']:.0f} | "
                    f"{_fmt(r['steps_to_scratch_final'])} | {r['brax_mean_return']:.0f} ± {r['brax_std_return']:.0f} "
                    f"({r['brax_mean_forward_speed']:.2f}) | {r['mujoco_mean_return']:.0f} ± "
                    f"{r['mujoco_std_return']:.0f} ({r['mujoco_mean_forward_speed']:.2f}) | {bc_text} |")
        lines += ["", "| condition | final return (mean ± std over seeds) | mean curve: steps to R* | "
                  "Brax final (mean) | MuJoCo final (mean) | best run |", "|---|---:|---:|---:|---:|---|"]
        for condition, c in s["conditions"].items():
            lines.append(f"| {condition} | {c['final_return_mean']:.0f} ± {c['final_return_std']:.0f} | "
                         f"{_fmt(c['mean_curve_steps_to_scratch_final'])} | {c['brax_final_return_mean']:.0f} | "
                         f"{c['mujoco_final_return_mean']:.0f} | `{c['best_run']}` -> "
                         f"`best_{algo}_{condition}.zip/.pkl` |")
        lines += ["", "Env steps at which the mean curve first reaches a fraction of R*:", "",
                  "| condition | " + " | ".join(f"{f:.0%} ({f * s['scratch_final_return']:.0f})" for f in FRACTIONS)
                  + " |", "|---|" + "---:|" * len(FRACTIONS)]
        for condition, c in s["conditions"].items():
            lines.append(f"| {condition} | " + " | ".join(_fmt(c["mean_curve_steps_to"][f"{f:g}"]) for f in FRACTIONS)
                         + " |")
        lines.append("")
    return "\n".join(lines) + "\n"
