"""``cheetah-jax train CONFIG [--set section.key=value ...]``: PPO or SAC in Brax (see :mod:`cheetah_jax.rl.train`)."""

from __future__ import annotations

import argparse
import logging

from cheetah_jax.cli.arguments import add_overrides


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="training config (TOML), e.g. configs/train_ppo.toml")
    add_overrides(parser, "run.seed=1 --set warmstart.enabled=true")


def main(args: argparse.Namespace) -> int:
    from cheetah_jax.rl.train import load_train_config, train
    from cheetah_jax.rl.vecenv import enable_compilation_cache

    enable_compilation_cache()
    logging.basicConfig(format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    logging.getLogger("cheetah_jax").setLevel(logging.INFO)
    cfg = load_train_config(args.config, args.overrides)
    progress = train(cfg)
    last = progress["evaluations"][-1]
    print(f"{cfg.run_dir}: {last['timesteps']} steps, eval return {last['mean_return']:.1f} "
          f"+- {last['std_return']:.1f}, forward speed {last['mean_forward_speed']:.2f} m/s")
    return 0
