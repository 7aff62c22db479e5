"""``cheetah-jax demos CONFIG [--set section.key=value ...] [--dagger | --dagger-check]``: plans -> Brax
demonstrations; with ``--dagger``, the config's ``[dagger]`` instead: a clone of one recorded demonstration, refined
by DAgger with the MPC tracker labelling the clone's own states (:mod:`cheetah_jax.rl.dagger`; resumes an
interrupted run); with ``--dagger-check``, measurements of that run's expert, fits and label noise
(:mod:`cheetah_jax.rl.dagger_check`)."""

from __future__ import annotations

import argparse

from cheetah_jax.cli.arguments import add_overrides


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="demos config (TOML), e.g. configs/demos.toml")
    add_overrides(parser, "demos.episodes=2")
    stage = parser.add_mutually_exclusive_group()
    stage.add_argument("--dagger", action="store_true",
                       help="run the config's [dagger] (the demonstration must be recorded) instead of recording")
    stage.add_argument("--dagger-check", action="store_true",
                       help="measure the [dagger] run's expert from random starts, its clones' fit and the label "
                            "noise (dagger_check.json beside the run)")


def main(args: argparse.Namespace) -> int:
    from cheetah_jax.brax_bridge import demos

    cfg = demos.load_demos_config(args.config, args.overrides)
    if args.dagger or args.dagger_check:
        from cheetah_jax.config import ConfigError
        from cheetah_jax.rl import dagger, dagger_check

        if cfg.dagger is None:
            raise ConfigError(f"{args.config} has no [dagger] section: add one (see configs/demos_v5.toml)")
        if args.dagger_check:
            check = dagger_check.run(cfg, args.config, demos.expert_targets)
            print(f"DAgger check: {sorted(k for k in check if k not in ('config_file', 'provenance'))} measured")
            return 0
        rounds = dagger.run(cfg, args.config, demos.expert_targets)
        print(f"DAgger: {len(rounds)} rounds, best clone return {max(r.mean_return for r in rounds):.1f}")
        return 0
    rows = demos.run(cfg, args.config)
    print(demos.quality_table(rows))
    return 0
