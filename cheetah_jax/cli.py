"""The ``cheetah-jax`` command line: one verb per part of the study.

Each verb lives in its own module, imported only when that verb runs, and provides ``add_arguments(parser)``
and ``main(args) -> int``. Config errors (unknown keys, wrong types, impossible values, missing files) print
one line and exit with code 2.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys

from cheetah_jax.config import ConfigError

# verb -> (one-line description, module, add_arguments function, main function)
VERBS: dict[str, tuple[str, str, str, str]] = {
    "plan": ("solve one planning config and write DIR/plan.json", "cheetah_jax.plan_cli", "add_arguments", "main"),
    "verify": ("check a plan file against every constraint group", "cheetah_jax.verify_cli", "add_arguments", "main"),
    "run": ("run an experiment config (a suite of tasks x solvers)", "cheetah_jax.experiment_cli",
            "add_arguments", "main"),
    "compare": ("compare two plan files: cost, violations, contacts, timings", "cheetah_jax.compare",
                "add_arguments", "main"),
    "demos": ("turn plans into Brax demonstrations", "cheetah_jax.brax_bridge.cli", "add_arguments", "main"),
    "train": ("train an SB3 policy in Brax, from scratch or warm-started from demos", "cheetah_jax.rl.cli",
              "add_arguments_train", "main_train"),
    "evaluate": ("evaluate a trained policy (return, speed, rendering)", "cheetah_jax.rl.cli",
                 "add_arguments_evaluate", "main_evaluate"),
}


def _load(verb: str):
    _, module_name, add_name, main_name = VERBS[verb]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and module_name.startswith(exc.name):
            return None
        raise
    return getattr(module, add_name), getattr(module, main_name)


def _is_built(module_name: str) -> bool:
    try:
        return importlib.util.find_spec(module_name) is not None
    except ModuleNotFoundError:
        return False


def build_parser(verb: str | None = None) -> tuple[argparse.ArgumentParser, dict]:
    parser = argparse.ArgumentParser(prog="cheetah-jax", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    loaded = {}
    for name, (description, module_name, *_rest) in VERBS.items():
        built = _is_built(module_name)
        help_text = description if built else f"{description} (not built yet)"
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        if name == verb:
            loaded[name] = _load(name) if built else None
            if loaded[name] is None:
                sub_parser.add_argument("rest", nargs=argparse.REMAINDER)
            else:
                loaded[name][0](sub_parser)
    return parser, loaded


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    verb = next((a for a in argv if not a.startswith("-")), None)
    verb = verb if verb in VERBS else None
    parser, loaded = build_parser(verb)
    args = parser.parse_args(argv)
    if args.verb is None:
        parser.print_help()
        return 2
    if loaded.get(args.verb) is None:
        print(f"cheetah-jax {args.verb}: this part is not built yet.", file=sys.stderr)
        return 2
    try:
        return int(loaded[args.verb][1](args) or 0)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
