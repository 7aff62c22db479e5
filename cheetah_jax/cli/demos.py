"""``cheetah-jax demos CONFIG [--set section.key=value ...]``: plans -> Brax demonstrations."""

from __future__ import annotations

import argparse

from cheetah_jax.cli.arguments import add_overrides


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="demos config (TOML), e.g. configs/demos.toml")
    add_overrides(parser, "demos.episodes=2")


def main(args: argparse.Namespace) -> int:
    from cheetah_jax.brax_bridge import demos

    cfg = demos.load_demos_config(args.config, args.overrides)
    rows = demos.run(cfg, args.config)
    print(demos.quality_table(rows))
    return 0
