"""Every process we start ends with its parent, however the parent ends (SIGKILL included).

A worker that outlives its parent holds cores and memory and writes into a run that is no longer watched. Each
process we start (the runner's cell workers, the enumeration's Ipopt workers, a solver's child process) calls
:func:`end_with_parent` first thing, with the pid of the process that started it:

* on Linux the kernel sends it SIGKILL when the parent dies (``prctl(PR_SET_PDEATHSIG)``); SIGKILL cannot be
  ignored or caught, so a worker busy in a compiled call, or one that ignores SIGTERM, ends too;
* elsewhere a daemon thread polls ``os.getppid()`` and exits the process when it changes (the orphan is
  re-parented).

A worker that starts workers of its own arms them the same way, so a whole tree ends from the top down.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

_PR_SET_PDEATHSIG = 1
_POLL_S = 0.5


def end_with_parent(parent_pid: int) -> None:
    """Make this process end when ``parent_pid``, the process that started it, ends."""
    if sys.platform.startswith("linux") and _set_parent_death_signal(signal.SIGKILL):
        if os.getppid() != parent_pid:  # the parent died before the signal was armed
            os._exit(1)
        return
    threading.Thread(target=_exit_when_orphaned, args=(parent_pid,), name="end-with-parent", daemon=True).start()


def _set_parent_death_signal(sig: int) -> bool:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _exit_when_orphaned(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(_POLL_S)
    os._exit(1)
