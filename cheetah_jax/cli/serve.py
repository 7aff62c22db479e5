"""``cheetah-jax serve [--idle SECONDS]``: a planning server (:mod:`cheetah_jax.cli.server`).

It imports JAX and the solvers once, then runs every ``plan`` and ``verify`` command that a client of the same
code sends it, keeping the compiled programs between them, and logs one line per command. It stops after
``--idle`` seconds without a command, or at Ctrl-C, and removes its socket.
"""

from __future__ import annotations

import argparse

from cheetah_jax.cli import run_command
from cheetah_jax.cli.server import ServerError, serve
from cheetah_jax.config import ConfigError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--idle", type=float, default=1800.0,
                        help="seconds without a command after which the server stops (default 1800)")


def warm_up() -> None:
    """Import what every plan command needs before the first client waits for it."""
    import cheetah_jax.cli.plan  # noqa: F401
    import cheetah_jax.solvers.run  # noqa: F401


def main(args: argparse.Namespace) -> int:
    try:
        serve(run_command, args.idle, announce=lambda line: print(line, flush=True), warm_up=warm_up)
    except ServerError as exc:
        raise ConfigError(str(exc)) from exc
    return 0
