"""``cheetah-jax verify PLAN.json [--tol T] [--json]``: exit 0 only if every group is within tolerance."""

from __future__ import annotations

import argparse
import json

from cheetah_jax.verify import DEFAULT_TOL


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("plan", help="a plan file (plan.json)")
    parser.add_argument("--tol", type=float, default=DEFAULT_TOL, help=f"tolerance (default {DEFAULT_TOL:g})")
    parser.add_argument("--json", action="store_true", help="print {group: {max_violation, knot, foot}} as JSON")


def main(args: argparse.Namespace) -> int:
    from cheetah_jax.plan import load_plan
    from cheetah_jax.verify import format_report, verify

    result = verify(load_plan(args.plan), tol=args.tol)
    print(json.dumps(result.to_dict(), indent=2) if args.json else format_report(result))
    return 0 if result.ok else 1
