"""``cheetah-jax compare PLAN_A PLAN_B [--out FIG]``: cost, violations, contact schedules, timings, overlay figure."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("plan_a", type=Path)
    parser.add_argument("plan_b", type=Path)
    parser.add_argument("--out", type=Path, help="overlay figure (default: comparison.png beside PLAN_B)")


def main(args: argparse.Namespace) -> int:
    from cheetah_jax.compare import compare_plans, format_comparison
    from cheetah_jax.plan import load_plan
    from cheetah_jax.plots import plot_overlay

    a, b = load_plan(args.plan_a), load_plan(args.plan_b)
    print(format_comparison(compare_plans(a, b), (str(args.plan_a), str(args.plan_b))))
    drawable = [(p, str(n)) for p, n in ((a, "A"), (b, "B")) if p.variables is not None]
    if drawable:
        out = args.out or args.plan_b.parent / "comparison.png"
        plot_overlay([p for p, _ in drawable], [n for _, n in drawable], out)
        print(f"wrote {out}")
    return 0
