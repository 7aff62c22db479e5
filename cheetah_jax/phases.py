"""Where a command's time goes: the seconds of each phase of a call, recorded where they are spent.

A phase is one of :data:`PHASES`; code that spends time in one wraps it in :func:`phase` (or adds a measured span
with :func:`record`), naming what it did (``"the fixed-contact interior point for 4 x 10 knots"``). Events say
how a compiled program was obtained (``traced``: traced and lowered here and saved; ``loaded``: read from the
saved programs; ``in process``: compiled earlier in this process) and whether the persistent compilation cache
served its executable. The record is per process (:data:`TIMELINE`); a solve in a child process sends its
record back (:func:`snapshot`, :func:`merge`). ``cheetah-jax plan`` writes it into ``plan.json``
(``solver.phases``) and prints the totals.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from typing import Any

PHASES = ("imports", "problem build", "tracing and lowering", "compile or cache load", "iterations", "search",
          "verification", "writing", "other")  # other: a solver's seconds that no phase above accounts for


@dataclasses.dataclass
class Timeline:
    """Spans ``{"phase", "what", "seconds"}`` in the order they ended, and events ``{"event", ...}``."""

    spans: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    events: list[dict[str, Any]] = dataclasses.field(default_factory=list)

    def totals(self) -> dict[str, float]:
        """Seconds per phase, in :data:`PHASES` order (phases never entered left out)."""
        out = {name: 0.0 for name in PHASES}
        for span in self.spans:
            out[span["phase"]] += span["seconds"]
        return {name: seconds for name, seconds in out.items() if any(s["phase"] == name for s in self.spans)}


TIMELINE = Timeline()


def record(name: str, seconds: float, what: str = "") -> None:
    """Add ``seconds`` spent in phase ``name`` doing ``what``."""
    if name not in PHASES:
        raise ValueError(f"unknown phase {name!r}; phases are {PHASES}")
    TIMELINE.spans.append({"phase": name, "what": what, "seconds": float(seconds)})


@contextlib.contextmanager
def phase(name: str, what: str = ""):
    """Time the block as phase ``name``."""
    started = time.perf_counter()
    try:
        yield
    finally:
        record(name, time.perf_counter() - started, what)


def event(kind: str, **fields: Any) -> None:
    TIMELINE.events.append({"event": kind, **fields})


def events(kind: str) -> list[dict[str, Any]]:
    return [e for e in TIMELINE.events if e["event"] == kind]


def reset() -> None:
    TIMELINE.spans.clear()
    TIMELINE.events.clear()


def process_age() -> float | None:
    """Seconds since this process started, from Linux's /proc (10 ms resolution); None where that cannot be read.

    Both the process's start (``/proc/self/stat``) and the clock (``/proc/uptime``) count from boot, so the age
    is exact to their resolution; the boot time of ``/proc/stat`` is whole seconds and would add up to 1 s."""
    import os

    try:
        ticks = int(open("/proc/self/stat").read().rpartition(")")[2].split()[19])
        uptime = float(open("/proc/uptime").read().split()[0])
    except (OSError, ValueError, IndexError):
        return None
    return max(uptime - ticks / os.sysconf("SC_CLK_TCK"), 0.0)


def mark() -> tuple[int, int]:
    """Where the record stands now (spans, events): :func:`snapshot` and :func:`seconds` from here on."""
    return len(TIMELINE.spans), len(TIMELINE.events)


def seconds(since: tuple[int, int] = (0, 0)) -> float:
    """Seconds recorded since ``since``."""
    return sum(span["seconds"] for span in TIMELINE.spans[since[0]:])


def snapshot(since: tuple[int, int] = (0, 0)) -> dict[str, Any]:
    """The record since ``since`` (default all of it) as JSON-ready data: totals per phase, spans, events."""
    part = Timeline(TIMELINE.spans[since[0]:], TIMELINE.events[since[1]:])
    return {"totals_s": part.totals(), "spans": list(part.spans), "events": list(part.events)}


def merge(data: dict[str, Any]) -> None:
    """Add a :func:`snapshot` of another process (a solve's child) to this process's record."""
    TIMELINE.spans.extend(data["spans"])
    TIMELINE.events.extend(data["events"])


def summary(totals: dict[str, float]) -> str:
    """``imports 1.20 s, tracing and lowering 4.10 s, ...``"""
    return ", ".join(f"{name} {seconds:.2f} s" for name, seconds in totals.items())
