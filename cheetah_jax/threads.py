"""Independent compiled calls on every core: XLA releases Python's lock while a call runs, so threads run several.

A fixed-contact solve or a homotopy stage is a chain of small XLA operations that keeps one core busy; on a
machine with more, independent calls (the schedule search's batch, the enumeration's chunks, the homotopy's
starts) can run side by side. Measured on the 2-core machine (``configs/translate.toml``, 16 schedules of the
search, compiled solver, nothing else running): 1.72-1.74 s one after another, 1.03-1.20 s on two threads. The
results are those of the calls one after another: each call is deterministic and none reads another's. JAX's
64-bit mode, which ``jax.enable_x64`` sets per thread, is carried into the threads.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Iterable, TypeVar

Item = TypeVar("Item")
Result = TypeVar("Result")


def cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def resolve(requested: int) -> int:
    """A config's thread count: ``requested``, or one per core for 0."""
    return requested if requested > 0 else cores()


def map_calls(function: Callable[[Item], Result], items: Iterable[Item], threads: int) -> list[Result]:
    """``[function(item) for item in items]``, on up to ``threads`` threads at once, in the items' order."""
    items = list(items)
    if threads <= 1 or len(items) <= 1:
        return [function(item) for item in items]
    import jax

    x64 = bool(jax.config.jax_enable_x64)  # the caller's: ``jax.enable_x64`` sets it for its own thread only

    def call(item: Item) -> Result:
        with jax.enable_x64(x64):
            return function(item)

    with ThreadPoolExecutor(min(threads, len(items))) as pool:
        return list(pool.map(call, items))
