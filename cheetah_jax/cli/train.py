"""``cheetah-jax train CONFIG [--set section.key=value ...]``: PPO or SAC in Brax (see :mod:`cheetah_jax.rl.train`)."""

from __future__ import annotations

import argparse
import shlex

from cheetah_jax.cli.arguments import add_overrides


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="training config (TOML), e.g. configs/train_ppo.toml")
    add_overrides(parser, "run.seed=1 --set warmstart.condition=clone")


def main(args: argparse.Namespace) -> int:
    from cheetah_jax.rl.train import load_train_config, train
    cfg = load_train_config(args.config, args.overrides)
    try:
        progress = train(cfg)
    except KeyboardInterrupt:
        overrides = [word for item in args.overrides for word in ("--set", item)]
        again = shlex.join(["cheetah-jax", "train", args.config, *overrides])
        raise KeyboardInterrupt(f"resume with {again} (it continues from the last checkpoint in {cfg.run_dir})") \
            from None
    last = progress["evaluations"][-1]
    print(f"{cfg.run_dir}: {last['timesteps']} steps, eval return {last['mean_return']:.1f} "
          f"+- {last['std_return']:.1f}, forward speed {last['mean_forward_speed']:.2f} m/s")
    return 0
