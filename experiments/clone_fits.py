"""Clone fits: which behaviour-cloning recipe drives best on one set of labelled states.

DAgger (:mod:`cheetah_jax.rl.dagger`) pays for its labels with simulation; how a clone is fitted to them is free
to vary. For one data file (a DAgger run's aggregated ``dagger.npz``, or a demonstration's ``demo.npz``), every
``[[clone_fits.variant]]`` (its ``bc`` keys over the base recipe ``[clone_fits.bc]``, and its ``learner``: ``--set``
overrides of the learner's training config, such as its network) is fitted as a fresh PPO clone
(:func:`cheetah_jax.rl.dagger.make_fit`: the learner of ``train_config``, its normaliser set from the data) once per
seed of ``seeds`` (the order of its batches and its input noise; every clone starts from the learner's
``run.seed`` weights), and each clone drives ``eval_episodes`` deterministic
episodes of ``eval_steps`` steps from the env's random starts (PRNG seed ``eval_seed``, as DAgger evaluates its
rounds). A variant's score is the mean over its seeds of each clone's mean return; the seeds' spread says how much
of a difference between variants one fit's luck can make.

Outputs in the run directory: ``cells/<variant>_s<seed>.json`` (one clone each, resumable), ``clone_fits.json``,
``clone_fits.png`` (every episode's return, by variant and seed) and ``README.md``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from cheetah_jax import experiments
from cheetah_jax.config import ConfigError, load_section
from cheetah_jax.io import atomic_write_text, write_json
from cheetah_jax.runner import Cell, run_cells

REPORT_FILE = "README.md"
QUICK = {"steps": 200, "eval_episodes": 2, "eval_steps": 20, "epochs": 1, "net_arch": [16, 16]}


@dataclasses.dataclass(frozen=True)
class ExperimentSection(experiments.ExperimentSection):
    kind: str = "clone_fits"
    name: str = "clone_fits"


@dataclasses.dataclass(frozen=True)
class Variant:
    name: str = ""
    bc: dict = dataclasses.field(default_factory=dict)  # keys of cheetah_jax.rl.bc.BCConfig over [clone_fits.bc]
    learner: tuple[str, ...] = ()  # --set overrides of train_config for this variant, e.g. "run.net_arch=[512, 512]"

    def describe(self) -> str:
        return ", ".join([*(f"{k} = {v!r}" for k, v in self.bc.items()), *self.learner]) or "-"


@dataclasses.dataclass(frozen=True)
class CloneFitsSection:
    data: str = ""  # a DAgger run's dagger.npz or a demonstration's demo.npz
    steps: int = 0  # fit on the first this many transitions (0: all)
    extra_data: tuple[str, ...] = ()  # more labelled files appended to data (after its first `steps`), every
    # recorded segment once: a segment equal to one already in (the same demo.npz that starts every DAgger run's
    # data) is left out
    env: str = "halfcheetah_v5"  # the Brax env the data was recorded in, and the clones drive in
    train_config: str = "configs/train_ppo.toml"  # the learner (PPO): network and normaliser
    seeds: tuple[int, ...] = (0, 1, 2)  # one clone per variant and seed
    eval_episodes: int = 10
    eval_steps: int = 1000
    eval_seed: int = 12345
    bc: dict = dataclasses.field(default_factory=dict)  # the base recipe (BCConfig keys; DAgger's defaults under it)
    variant: tuple[Variant, ...] = ()

    def validate(self) -> None:
        if not self.data:
            raise ConfigError("clone_fits.data is empty: name a dagger.npz or demo.npz to fit clones on")
        if not self.variant:
            raise ConfigError("clone_fits.variant is empty: add at least one [[clone_fits.variant]] with a name")
        names = [v.name for v in self.variant]
        if "" in names or len(set(names)) != len(names):
            raise ConfigError(f"clone_fits.variant names {names} must be distinct and not empty")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"clone_fits.seeds = {list(self.seeds)}: distinct fit seeds, at least one")
        for name in ("eval_episodes", "eval_steps"):
            if getattr(self, name) < 1:
                raise ConfigError(f"clone_fits.{name} = {getattr(self, name)} is impossible: it must be >= 1")
        if self.steps < 0:
            raise ConfigError(f"clone_fits.steps = {self.steps}: a number of transitions, >= 0 (0: all)")
        for variant in self.variant:
            recipe(self, variant)


@dataclasses.dataclass(frozen=True)
class CloneFitsConfig:
    experiment: ExperimentSection = ExperimentSection()
    clone_fits: CloneFitsSection = CloneFitsSection()
    quick_run: bool = False


def recipe(section: CloneFitsSection, variant: Variant):
    """The variant's :class:`~cheetah_jax.rl.bc.BCConfig`: DAgger's cloning, the base keys, then the variant's."""
    from cheetah_jax.rl.dagger import DaggerOptions

    merged = {**dataclasses.asdict(DaggerOptions().bc), **section.bc, **variant.bc}
    return load_section(type(DaggerOptions().bc), merged, f"clone_fits.variant.{variant.name}.bc")


def load(raw: dict, quick: bool) -> CloneFitsConfig:
    cfg = load_section(CloneFitsConfig, raw, "config")
    section = cfg.clone_fits
    for path in (section.data, *section.extra_data):
        if not Path(path).is_file():
            raise ConfigError(f"clone_fits data '{path}' does not exist: make it first (cheetah-jax demos "
                              "CONFIG --dagger writes dagger.npz, cheetah-jax demos CONFIG demo.npz)")
    from cheetah_jax.rl import train

    for variant in section.variant:
        try:
            train.load_train_config(section.train_config, list(variant.learner))
        except ConfigError as error:
            raise ConfigError(f"clone_fits.variant.{variant.name}.learner: {error}") from None
    if quick:
        section = dataclasses.replace(section, seeds=section.seeds[:1], steps=QUICK["steps"],
                                      eval_episodes=QUICK["eval_episodes"], eval_steps=QUICK["eval_steps"])
        cfg = dataclasses.replace(cfg, clone_fits=section, quick_run=True)
    return cfg


def build_cells(cfg: CloneFitsConfig) -> list[Cell]:
    section = cfg.clone_fits
    quick_net = [f"run.net_arch={QUICK['net_arch']}"] if cfg.quick_run else []
    quick = {"epochs": QUICK["epochs"]} if cfg.quick_run else {}
    return [Cell(f"{v.name}_s{seed}", {"variant": v.name, "seed": seed, "data": section.data, "steps": section.steps,
                                       "extra_data": list(section.extra_data),
                                       "env": section.env, "train_config": section.train_config,
                                       "train_sets": [f"run.env='{section.env}'", *v.learner, *quick_net],
                                       "bc": {**dataclasses.asdict(recipe(section, v)), "seed": seed, **quick},
                                       "eval": [section.eval_episodes, section.eval_steps, section.eval_seed]})
            for v in section.variant for seed in section.seeds]


def with_new_segments(data, more):
    """``data`` and the recorded segments of ``more`` that are not in it already (equal states and labels), both
    :class:`~cheetah_jax.rl.bc.Demos`."""
    from cheetah_jax.rl.bc import Demos, segments

    def key(part, start: int, stop: int) -> bytes:
        return part.obs[start:stop].tobytes() + part.actions[start:stop].tobytes()

    seen = {key(data, *span) for span in segments(data.ends)}
    keep = np.zeros(len(more.rewards), dtype=bool)
    for start, stop in segments(more.ends):
        keep[start:stop] = key(more, start, stop) not in seen
    return Demos(*(np.concatenate([a, b[keep]]) for a, b in zip(data, more)))


_EVALUATORS: dict = {}  # one compiled evaluation per worker process and evaluation setting


def fit_and_drive(run_dir: Path, cell: Cell) -> dict:
    """One cell: a fresh clone fitted on the data, its closed-loop returns and its fit's action error."""
    import time

    from cheetah_jax.brax_bridge import tracking
    from cheetah_jax.rl import bc, dagger, dagger_check, train
    from cheetah_jax.rl.dagger_run import load_data
    from cheetah_jax.rl.jax_policy import jax_policy

    p = cell.payload
    data = load_data(Path(p["data"]))
    if p["steps"]:
        data = dagger_check.prefix(data, p["steps"])
    for path in p.get("extra_data", []):
        data = with_new_segments(data, load_data(Path(path)))
    learner = train.load_train_config(p["train_config"], p["train_sets"])
    started = time.perf_counter()
    fit = dagger.make_fit(learner, bc.BCConfig(**p["bc"]), p["env"], run_dir / "tb")
    policy = fit(data)
    fit_s = time.perf_counter() - started
    held_out = fit.history.get("held_out_mse", [])
    kept = bc.epoch_kept(fit.history)
    key = (p["env"], *p["eval"])
    if key not in _EVALUATORS:
        _EVALUATORS[key] = dagger.make_evaluator(tracking.make_env(p["env"]), p["eval"][1], p["eval"][0],
                                                 p["eval"][2])
    returns = _EVALUATORS[key](jax_policy(*policy)).sum(axis=1)
    return {"variant": p["variant"], "seed": p["seed"], "bc": p["bc"], "data_steps": int(len(data.rewards)),
            "returns": [float(r) for r in returns], "mean_return": float(np.mean(returns)),
            "train_mse": dagger.action_error(policy, data), "fit_s": fit_s,
            "epochs_run": len(fit.history["actor_nll"]), "epoch_kept": kept,
            "held_out_mse": held_out[kept - 1] if held_out else None, "held_out_curve": held_out}


def summary_rows(cfg: CloneFitsConfig, results: dict[str, dict]) -> list[dict]:
    rows = []
    for v in cfg.clone_fits.variant:
        cells = [results[f"{v.name}_s{seed}"] for seed in cfg.clone_fits.seeds]
        failed = [c for c in cells if "mean_return" not in c]
        means = [c["mean_return"] for c in cells if "mean_return" in c]
        episodes = [r for c in cells if "returns" in c for r in c["returns"]]
        rows.append({"variant": v.name, "bc": v.bc, "learner": list(v.learner), "recipe": v.describe(),
                     "seeds": list(cfg.clone_fits.seeds), "failed": len(failed),
                     "seed_means": means, "mean": float(np.mean(means)) if means else None,
                     "seed_std": float(np.std(means, ddof=1)) if len(means) > 1 else None,
                     "worst_episode": min(episodes) if episodes else None,
                     "train_mse": [c.get("train_mse") for c in cells],
                     "held_out_mse": [c.get("held_out_mse") for c in cells],
                     "epoch_kept": [c.get("epoch_kept") for c in cells]})
    return rows


def plot(cfg: CloneFitsConfig, results: dict[str, dict], path: Path) -> Path:
    import matplotlib.pyplot as plt

    from cheetah_jax.plots import save_figure

    section = cfg.clone_fits
    curves = any(cell.get("held_out_curve") for cell in results.values())
    fig, axes = plt.subplots(1, 2 if curves else 1, figsize=(max(5.0, 1.3 * len(section.variant) + 2)
                                                              + (5.0 if curves else 0.0), 3.8), squeeze=False)
    ax = axes[0, 0]
    width = 0.6 / max(1, len(section.seeds))
    for i, v in enumerate(section.variant):
        for j, seed in enumerate(section.seeds):
            cell = results[f"{v.name}_s{seed}"]
            if "returns" not in cell:
                continue
            x = i - 0.3 + (j + 0.5) * width
            ax.plot(np.full(len(cell["returns"]), x), cell["returns"], ".", color=f"C{j}", alpha=0.6,
                    label=f"seed {seed}" if i == 0 else None)
            ax.plot([x - 0.4 * width, x + 0.4 * width], [cell["mean_return"]] * 2, "-", color="k", lw=2)
    ax.set_xticks(range(len(section.variant)), [v.name for v in section.variant], rotation=20)
    ax.set_ylabel(f"return over {section.eval_steps} steps")
    ax.set_title("every episode of every clone (dots), each clone's mean (bar)")
    ax.legend(fontsize=8)
    if curves:
        ax = axes[0, 1]
        for i, v in enumerate(section.variant):
            for j, seed in enumerate(section.seeds):
                curve = results[f"{v.name}_s{seed}"].get("held_out_curve")
                if curve:
                    ax.plot(range(1, len(curve) + 1), curve, color=f"C{i}", ls=("-", "--", ":", "-.")[j % 4],
                            label=f"{v.name}, seed {seed}")
        ax.set_xlabel("epoch")
        ax.set_ylabel("action MSE on the held-out steps")
        ax.set_yscale("log")
        ax.set_title("held-out error while fitting")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def readme(cfg: CloneFitsConfig, rows: list[dict]) -> str:
    section = cfg.clone_fits
    fmt = lambda x: "-" if x is None else f"{x:,.0f}"  # noqa: E731
    base = "DAgger's defaults"
    lines = [f"# Clone fits{' (quick)' if cfg.quick_run else ''}", "",
             f"Fresh PPO clones (`{section.train_config}`) fitted on `{section.data}`"
             f"{f' (first {section.steps} steps)' if section.steps else ''}"
             f"{''.join(f' + `{path}`' for path in section.extra_data)}, one per variant and seed "
             f"{list(section.seeds)}; each drives {section.eval_episodes} episodes of {section.eval_steps} steps from "
             f"`{section.env}`'s random starts (seed {section.eval_seed}). Base recipe: {section.bc or base}.",
             "", "| variant | over the base | mean of the clones' means | the clones' means | sd between seeds | "
             "worst episode | action MSE on the data (its held-out part) | epoch kept |",
             "|---|---|---:|---|---:|---:|---|---|"]
    for r in rows:
        mse = " ".join("-" if m is None else f"{m:.3f}" + ("" if h is None else f" ({h:.3f})")
                       for m, h in zip(r["train_mse"], r["held_out_mse"]))
        means = ", ".join(fmt(m) for m in r["seed_means"]) + (f" ({r['failed']} failed)" if r["failed"] else "")
        kept = " ".join("-" if e is None else str(e) for e in r["epoch_kept"])
        lines.append(f"| {r['variant']} | {r['recipe']} | {fmt(r['mean'])} | {means} | {fmt(r['seed_std'])} | "
                     f"{fmt(r['worst_episode'])} | {mse} | {kept} |")
    lines += ["", "![every episode](clone_fits.png)", ""]
    return "\n".join(lines)


def run(cfg: CloneFitsConfig, run_dir: Path) -> int:
    results = run_cells(fit_and_drive, build_cells(cfg), run_dir, "local", cfg.experiment.workers,
                        describe=lambda c: c.key)
    rows = summary_rows(cfg, results)
    write_json(run_dir / "clone_fits.json", {"variants": rows, "cells": results})
    plot(cfg, results, run_dir / "clone_fits.png")
    atomic_write_text(run_dir / REPORT_FILE, readme(cfg, rows))
    return 0 if not any(r["failed"] for r in rows) else 1
