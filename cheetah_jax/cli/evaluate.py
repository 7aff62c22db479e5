"""``cheetah-jax evaluate POLICY``: return and forward speed in Brax and MuJoCo, optional rendering
(see :mod:`cheetah_jax.rl.evaluate`)."""

from __future__ import annotations

import argparse
import os

from cheetah_jax.config import ConfigError

# GIF rendering needs an OpenGL context without a display; MuJoCo reads this when it is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("policy", help="SB3 policy .zip (its VecNormalize statistics: the same path with .pkl)")
    parser.add_argument("--episodes", type=int, default=10, help="episodes (run in parallel)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the initial states")
    parser.add_argument("--simulator", choices=("brax", "mujoco", "both"), default="both",
                        help="Brax half-cheetah, Gymnasium MuJoCo HalfCheetah-v5, or both")
    parser.add_argument("--render", metavar="OUT.html|OUT.gif", help="also render one Brax episode to this file")
    parser.add_argument("--max-episode-steps", type=int, default=1000, help="episode length (truncation)")
    parser.add_argument("--json", metavar="OUT.json", help="write the results to this JSON file")


def main(args: argparse.Namespace) -> int:
    from cheetah_jax.io import provenance, write_json
    from cheetah_jax.rl.evaluate import SIMULATORS, load_policy, make_env, render_rollout, run_episodes
    if args.episodes < 1:
        raise ConfigError(f"--episodes {args.episodes} is impossible: it must be >= 1")
    if args.render and not args.render.endswith((".html", ".gif")):
        raise ConfigError(f"--render '{args.render}' must end in .html or .gif")
    model, stats = load_policy(args.policy)
    simulators = SIMULATORS if args.simulator == "both" else (args.simulator,)
    results = {}
    for simulator in simulators:
        result = run_episodes(model, make_env(simulator, args.episodes, args.max_episode_steps), stats, args.seed)
        results[simulator] = result
        print(f"{simulator}: return {result['mean_return']:.1f} +- {result['std_return']:.1f} over "
              f"{args.episodes} episodes, forward speed {result['mean_forward_speed']:.2f} m/s")
    if args.render:
        rendered = render_rollout(model, stats, args.render, args.seed, args.max_episode_steps)
        print(f"rendered one Brax episode (return {rendered['mean_return']:.1f}) to {args.render}")
    if args.json:
        write_json(args.json, {"policy": args.policy, "episodes": args.episodes, "seed": args.seed,
                               "results": results, "provenance": provenance()})
    return 0
