"""``cheetah-jax evaluate POLICY``: return and forward speed in Brax and MuJoCo, optional rendering
(see :mod:`cheetah_jax.rl.evaluate`)."""

from __future__ import annotations

import argparse
import os

# GIF rendering needs an OpenGL context without a display; MuJoCo reads this when it is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("policy", help="SB3 policy .zip (its VecNormalize statistics: the same path with .pkl)")
    parser.add_argument("--episodes", type=int, default=10, help="episodes (run in parallel)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the initial states")
    parser.add_argument("--simulator", choices=("brax", "mujoco", "both"), default="both",
                        help="Brax half-cheetah (--env), Gymnasium MuJoCo HalfCheetah-v5, or both")
    parser.add_argument("--env", default="halfcheetah", choices=("halfcheetah", "halfcheetah_v5"),
                        help="the Brax environment: stock halfcheetah or halfcheetah_v5 (Gymnasium's model)")
    parser.add_argument("--render", metavar="OUT.html|OUT.gif", help="also render Brax episode 0 to this file")
    parser.add_argument("--max-episode-steps", type=int, default=1000, help="episode length (truncation)")
    parser.add_argument("--json", metavar="OUT.json", help="write the results to this JSON file")


def main(args: argparse.Namespace) -> int:
    from cheetah_jax.io import provenance, write_json
    from cheetah_jax.rl.evaluate import SIMULATORS, evaluate_policy

    simulators = SIMULATORS if args.simulator == "both" else (args.simulator,)
    results = evaluate_policy(args.policy, args.episodes, args.seed, simulators, args.max_episode_steps,
                              args.env, args.render)
    for simulator, result in results.items():
        print(f"{simulator}: return {result['mean_return']:.1f} +- {result['std_return']:.1f} over "
              f"{args.episodes} episodes, forward speed {result['mean_forward_speed']:.2f} m/s")
    if args.render:
        print(f"rendered Brax episode 0 to {args.render}")
    if args.json:
        write_json(args.json, {"policy": args.policy, "env": args.env, "episodes": args.episodes, "seed": args.seed,
                               "results": results, "provenance": provenance()})
    return 0
