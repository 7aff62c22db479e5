"""``cheetah-jax demos CONFIG [--output DIR] [--no-tune]``: plans -> Brax demonstrations (see `demos`)."""

from __future__ import annotations

import argparse
import dataclasses


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="demos config (TOML), e.g. configs/demos.toml")
    parser.add_argument("--output", help="output directory (overrides demos.output)")
    parser.add_argument("--no-tune", action="store_true", help="record the [controller] gains without tuning")


def main(args: argparse.Namespace) -> int:
    from cheetah_jax.brax_bridge import demos

    cfg = demos.load_demos_config(args.config)
    run_options = cfg.demos
    if args.output:
        run_options = dataclasses.replace(run_options, output=args.output)
    if args.no_tune:
        run_options = dataclasses.replace(run_options, tune=False)
    cfg = dataclasses.replace(cfg, demos=run_options)
    rows = demos.run(cfg, args.config)
    print(demos.quality_table(rows))
    return 0
