"""Run independent cells of an experiment through one executor, resumably.

A *cell* is one unit of work with a unique key (for the solver comparison: one task x one solver). Its result
is a JSON file ``run_dir/cells/<key>.json`` written atomically by the worker when the cell finishes, so an
interrupted run is resumed by running again on the same directory: finished cells are kept and skipped. A cell
may name another cell it depends on (a solver started from another's plan); it is submitted once that one is
done. Cells run in local processes (``spawn``, so each has its own JAX/SCIP state) or on Ray (``executor =
"ray"``, a local instance or a cluster address; the run directory must then be on a shared filesystem).

Interruption: a cell's file appears whole or not at all (written atomically), so a run killed at any moment
(SIGKILL included) keeps every finished cell and reruns the rest on resume. Local workers ignore SIGINT; on
Ctrl-C the runner terminates them (their running cells are lost and rerun on resume) and re-raises
KeyboardInterrupt, so the command can say how to resume.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import json
import logging
import multiprocessing
import os
import signal
import sys
import time
import traceback
from pathlib import Path
from typing import Any, Callable, Sequence

from tqdm import tqdm

from cheetah_jax.io import log_progress, write_json
from cheetah_jax.lifetime import end_with_parent


@dataclasses.dataclass(frozen=True)
class Cell:
    key: str
    payload: dict[str, Any]
    depends_on: str | None = None


def cell_path(run_dir: Path, key: str) -> Path:
    return Path(run_dir) / "cells" / f"{key}.json"


def finished_cells(run_dir: Path) -> dict[str, dict]:
    out = {}
    for path in sorted((Path(run_dir) / "cells").glob("*.json")):
        out[path.stem] = json.loads(path.read_text())
    return out


def _execute(work: Callable[[Path, Cell], dict], run_dir: str, cell: Cell) -> dict:
    """Worker side: run one cell, and record its outcome (a crash included) atomically."""
    started = time.perf_counter()
    try:
        result = work(Path(run_dir), cell)
    except Exception as exc:  # the run goes on; the cell records why it failed
        result = {"status": "error", "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}
    result = {"key": cell.key, "wall_time_s": time.perf_counter() - started, **result}
    write_json(cell_path(Path(run_dir), cell.key), result)
    return result


def _start_worker(parent_pid: int, log_level: int) -> None:
    end_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the runner's to handle (inherited by the cell's children)
    if log_level:  # a spawned worker starts with no logging set up: print the progress lines the parent prints
        log_progress(log_level)


class LocalExecutor:
    def __init__(self, workers: int):
        self._pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                            initializer=_start_worker,
                                            initargs=(os.getpid(), logging.getLogger("cheetah_jax").level))

    def submit(self, work, run_dir: str, cell: Cell) -> cf.Future:
        return self._pool.submit(_execute, work, run_dir, cell)

    def shutdown(self, interrupted: bool = False) -> None:
        if interrupted:  # stop running cells now (Python 3.14's terminate_workers() does the same)
            for process in list(self._pool._processes.values()):
                process.terminate()
        self._pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor:
    def __init__(self, workers: int, address: str = ""):
        import ray

        self._ray = ray
        if not ray.is_initialized():
            # a local instance's workers import what this process imports (its sys.path, tests included)
            runtime_env = None if address else {"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}}
            ray.init(address=address or None, num_cpus=None if address else workers, include_dashboard=False,
                     log_to_driver=False, runtime_env=runtime_env)
        self._remote = ray.remote(num_cpus=1)(_execute)

    def submit(self, work, run_dir: str, cell: Cell) -> cf.Future:
        return self._remote.remote(work, run_dir, cell).future()

    def shutdown(self, interrupted: bool = False) -> None:
        self._ray.shutdown()


def make_executor(kind: str, workers: int, address: str = ""):
    if kind == "local":
        return LocalExecutor(workers)
    if kind == "ray":
        return RayExecutor(workers, address)
    raise ValueError(f"unknown executor '{kind}'")


def run_cells(work: Callable[[Path, Cell], dict], cells: Sequence[Cell], run_dir: Path, executor_kind: str = "local",
              workers: int = 1, address: str = "", describe: Callable[[Cell], str] = lambda c: c.key) -> dict[str, dict]:
    """Run every unfinished cell; return all results by key. ``work`` must be a module-level function."""
    keys = [c.key for c in cells]
    if len(set(keys)) != len(keys):
        raise ValueError("cell keys must be unique")
    done = {k: v for k, v in finished_cells(run_dir).items() if k in set(keys)}
    pending = [c for c in cells if c.key not in done]
    bar = tqdm(total=len(cells), initial=len(done), desc="cells", unit="cell", dynamic_ncols=True)
    if done:
        bar.write(f"resuming: {len(done)} finished cells kept, {len(pending)} to run")
    if not pending:
        bar.close()
        return done
    executor = make_executor(executor_kind, workers, address)
    running: dict[cf.Future, Cell] = {}
    last = ""  # the cell that finished last, and its status: shown beside the cells still running
    interrupted = False
    try:
        while pending or running:
            ready = [c for c in pending if c.depends_on is None or c.depends_on in done]
            for cell in ready[: max(0, workers - len(running))]:
                pending.remove(cell)
                running[executor.submit(work, str(run_dir), cell)] = cell
            if not running:
                missing = sorted({c.depends_on for c in pending})
                raise RuntimeError(f"cells wait for unknown or failed cells: {missing}")
            bar.set_postfix_str(f"{last}running {', '.join(describe(c) for c in running.values())}")
            finished, _ = cf.wait(list(running), return_when=cf.FIRST_COMPLETED)
            for future in finished:
                cell = running.pop(future)
                done[cell.key] = future.result()
                last = f"{describe(cell)}: {done[cell.key].get('status')}; "
                bar.update(1)
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        executor.shutdown(interrupted)
        bar.close()
    return done
