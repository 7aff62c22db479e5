"""The ``cheetah-jax`` command line: one verb per part of the study, one module per verb.

Each verb module (``cheetah_jax.cli.<verb>``) provides ``add_arguments(parser)`` and ``main(args) -> int`` and is
imported only when its verb runs, so ``cheetah-jax verify`` never loads PyTorch. Library modules hold no
argparse. Config errors (unknown keys, wrong types, impossible values, missing files) print one line and exit
with code 2; Ctrl-C (SIGINT) prints one line, ``interrupted: resume with ...`` for a verb that can resume, and
exits with code 130. JAX's persistent compilation cache is on for every verb (:mod:`cheetah_jax.compilation`).
While ``cheetah-jax serve`` runs, ``plan`` and ``verify`` run in that process instead (:mod:`cheetah_jax.cli.server`).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from cheetah_jax import phases
from cheetah_jax.cli import server

VERBS: dict[str, str] = {
    "plan": "solve one planning config and write DIR/plan.json",
    "verify": "check a plan file against every constraint group",
    "run": "run an experiment config (a suite of tasks x solvers, or a training study)",
    "compare": "compare two plan files: cost, violations, contacts, timings",
    "demos": "turn plans into Brax demonstrations",
    "train": "train an SB3 policy in Brax, from scratch or warm-started from demos",
    "evaluate": "evaluate a trained policy (return, speed, rendering)",
    "serve": "keep JAX and the compiled programs in one process that runs later plan and verify commands",
}


DESCRIPTION = """\
Plan half-cheetah gaits with contact chosen by mixed-integer optimisation (SCIP, Bonmin, enumeration) or by a
relaxed JAX planner, check every plan against the exact constraints, and use the plans to warm-start RL
(stable-baselines3 PPO and SAC) in Brax."""

EXAMPLES = """\
examples:
  cheetah-jax plan configs/translate.toml --solver relaxed     plan one task, write plan.json, verify it
  cheetah-jax verify results/plans/translate/relaxed/plan.json  re-check that plan against the constraints
  cheetah-jax run configs/compare.toml --quick                 relaxed against exact plans on two tiny tasks
  cheetah-jax train configs/train_sac.toml                     train a policy in Brax
  cheetah-jax serve &                                          later plan commands skip JAX's start-up

'cheetah-jax VERB --help' lists a verb's options. Configs are TOML files in configs/; a wrong key or value is
reported in one line with exit code 2."""


def build_parser(verb: str | None = None) -> tuple[argparse.ArgumentParser, object | None]:
    """The parser with every verb listed; only ``verb``'s module is imported and given its arguments."""
    parser = argparse.ArgumentParser(prog="cheetah-jax", description=DESCRIPTION, epilog=EXAMPLES,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    module = None
    for name, description in VERBS.items():
        sub_parser = sub.add_parser(name, help=description, description=description)
        if name == verb:
            module = importlib.import_module(f"cheetah_jax.cli.{name}")
            module.add_arguments(sub_parser)
    return parser, module


def main(argv: list[str] | None = None) -> int:
    """The ``cheetah-jax`` command: ``argv`` (default the process's own), sent to a planning server of this code
    when one listens and the verb is one it serves (:mod:`cheetah_jax.cli.server`), else run here."""
    if argv is None:  # a command of its own: its start so far was Python's and our imports
        argv = sys.argv[1:]
        short = next((a for a in argv if not a.startswith("-")), None) in server.SERVED_VERBS
        if short:
            code = server.forward(argv)
            if code is not None:
                return code
        code = run_command(argv, imports_s=phases.process_age())
        if short:
            exit_now(code)
        return code
    return run_command(argv)


def exit_now(code: int) -> None:
    """End a ``plan`` or ``verify`` process without the interpreter's teardown: its files are written and closed
    (atomically) by then, and tearing down JAX's runtime and compiled programs took a few tenths of a second more
    than the command itself needed. Streams and logging are flushed first."""
    import logging

    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def run_command(argv: list[str], imports_s: float | None = None, served: bool = False) -> int:
    """Run the command ``argv`` in this process; ``imports_s``: the seconds its process spent starting (recorded as
    the ``imports`` phase), ``served``: a planning server runs it for a client (recorded as an event)."""
    phases.reset()  # a command's record starts here (a test may call several in one process)
    if imports_s is not None:
        phases.record("imports", imports_s, "Python's start and the command line's modules"
                      + (" (the client's; a planning server ran the command)" if served else ""))
    if served:
        phases.event("served", pid=os.getpid())
    verb = next((a for a in argv if not a.startswith("-")), None)
    parser, module = build_parser(verb if verb in VERBS else None)
    args = parser.parse_args(argv)
    if args.verb is None:
        parser.print_help()
        return 2
    from cheetah_jax.compilation import enable_compilation_cache  # here, not above: a client of a planning server
    from cheetah_jax.config import ConfigError  # imports no more than it needs to send its command line
    from cheetah_jax.io import log_progress

    with phases.phase("imports", "JAX"):
        enable_compilation_cache()
    log_progress()
    try:
        return int(module.main(args) or 0)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # a verb that can be resumed raises it again with how (see run, train)
        print(f"interrupted: {exc}" if str(exc) else "interrupted", file=sys.stderr)
        return 130
