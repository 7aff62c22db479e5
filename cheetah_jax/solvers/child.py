"""A solve that cannot be interrupted from inside runs in a child process, killed when its time is up.

Bonmin checks its time limit only between nodes, and the relaxed planner is one compiled XLA call: neither can
be stopped where it stands. :func:`solve_before` runs such a solve (``target(*args) -> SolverOutput``, a
module-level function) in a spawned child and waits for its answer until ``deadline + slack``; a child still
running then is killed and ``timed_out()`` is the result. A crash inside the child comes back as an error result
(:meth:`SolverOutput.crash`), never as a traceback on the terminal; the child logs progress as the parent does,
and its record of phases (:mod:`cheetah_jax.phases`) joins the parent's, its start and imports as ``imports``.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import time
from typing import Callable

from cheetah_jax import phases
from cheetah_jax.io import log_progress
from cheetah_jax.lifetime import end_with_parent
from cheetah_jax.solvers.output import SolverOutput


def solve_before(target: Callable[..., SolverOutput], args: tuple, deadline: float, slack: float,
                 timed_out: Callable[[], SolverOutput], start_given: bool) -> SolverOutput:
    """``target(*args)`` in a child process if it answers by ``deadline + slack`` (``time.time()``), else
    ``timed_out()``."""
    context = multiprocessing.get_context("spawn")  # fork is unsafe once JAX's threads run
    receive, send = context.Pipe(duplex=False)
    level = logging.getLogger("cheetah_jax").getEffectiveLevel()
    child = context.Process(target=_run, args=(os.getpid(), send, target, args, start_given, level),
                            daemon=True)
    spawned = time.time()
    child.start()
    send.close()
    try:
        if receive.poll(max(deadline + slack - time.time(), 0.0)):
            try:
                out, record, entered = receive.recv()
                phases.record("imports", entered - spawned, "the solver's child process: start and imports")
                phases.merge(record)
                return out
            except EOFError:
                child.join()
                raise RuntimeError(f"the solver's process ended without an answer (exit code {child.exitcode})"
                                   ) from None
        return timed_out()
    finally:
        child.kill()
        child.join()
        receive.close()


def _run(parent_pid: int, send, target, args: tuple, start_given: bool, log_level: int) -> None:
    entered = time.time()
    end_with_parent(parent_pid)
    log_progress(log_level)
    try:
        out = target(*args)
    except Exception as exc:  # reported through the pipe like any result
        out = SolverOutput.crash(exc, start_given)
    send.send((out, phases.snapshot(), entered))
    send.close()
