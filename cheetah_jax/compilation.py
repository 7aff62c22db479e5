"""JAX's persistent compilation cache and saved programs, on by default for every command.

Compiling the relaxed program or a Brax environment takes from seconds to over a minute; with the cache a second
process with the same program structure loads the compiled XLA executable from disk instead. The folder is
``$CHEETAH_JAX_CACHE`` if set (``off`` turns the cache off), else ``~/.cache/cheetah_jax/jax``.

The cache alone still leaves a second process tracing and lowering every program (seconds for the interior
point) just to find its cache key. So :func:`compile_once` also keeps each program, lowered once, as a
serialized ``jax.export`` module in ``<cache folder>/programs/``: the program as a function of its flattened
arguments, with the tree of its outputs. The file is named by a digest of everything the program depends on:
the caller's key (which must name the program's structure and static options), the arguments' tree, shapes and
dtypes, the source of this package, JAX's version, the platform and whether x64 is on; so an edit of the code
or a new structure never reuses a stale program. A later process deserializes it and compiles it (the
executable then comes from the persistent cache) without tracing; the :mod:`~cheetah_jax.phases` record says
``traced`` or ``loaded`` for every program.
"""

from __future__ import annotations

import functools
import hashlib
import os
import pickle
from pathlib import Path

DEFAULT_CACHE = Path.home() / ".cache" / "cheetah_jax" / "jax"
CACHE_VARIABLE = "CHEETAH_JAX_CACHE"


def cache_dir() -> Path | None:
    """The cache folder chosen by ``$CHEETAH_JAX_CACHE`` (None when it says ``off``)."""
    value = os.environ.get(CACHE_VARIABLE, "").strip()
    if value.lower() == "off":
        return None
    return Path(value) if value else DEFAULT_CACHE


def enable_compilation_cache(path: str | Path | None = None) -> Path | None:
    """Keep compiled XLA programs in ``path`` (default :func:`cache_dir`); returns the folder, or None if off."""
    import jax

    folder = Path(path) if path is not None else cache_dir()
    if folder is None:
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    return folder


#: Compiled programs kept in this process, the least recently used dropped first beyond this many: a compiled
#: interior point holds hundreds of MB, and a process that plans many structures (every slope angle is one) ran out
#: of memory keeping all of them. A dropped one is reloaded from the saved programs when needed again.
MAX_COMPILED = 24
_COMPILED: dict[object, object] = {}
PROGRAMS = "programs"  # the saved programs' folder inside the compilation cache folder


def programs_dir() -> Path | None:
    """Where saved programs go: beside the persistent cache's files, None while the cache is off."""
    import jax

    folder = jax.config.jax_compilation_cache_dir
    return Path(folder) / PROGRAMS if folder else None


def _source_digest() -> str:
    """A digest of this package's Python sources: a saved program is valid only for the code that traced it."""
    digest = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


#: Taken when this module is imported (a command's first moments), not at the first compile: a file edited while
#: a long process runs must not give that process's programs, traced from the old code, the new code's name.
SOURCE_DIGEST = _source_digest()


def digest(*parts) -> str:
    """A file name for what ``parts`` (reprs that name it) and this code, JAX version, platform and x64 decide."""
    import jax

    parts += (SOURCE_DIGEST, jax.__version__, jax.default_backend(), bool(jax.config.jax_enable_x64))
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:32]


def program_digest(key, leaves, in_tree) -> str:
    """The saved program's name: everything a lowered program depends on (see the module docstring)."""
    import jax

    shapes = [(tuple(jax.numpy.shape(leaf)), str(jax.numpy.result_type(leaf))) for leaf in leaves]
    return digest(repr(key), str(in_tree), repr(shapes))


def kept(key, compute, what: str):
    """``compute()``, a host-side analysis that takes seconds of op-by-op JAX (a program's sparsity pattern),
    once per ``key`` (which must name everything it depends on) across processes: pickled beside the saved
    programs while the cache is on. Recorded as a ``kept`` event, ``computed`` or ``loaded``."""
    from cheetah_jax import phases
    from cheetah_jax.io import atomic_write_bytes

    folder = programs_dir()
    path = None if folder is None else folder / f"{digest('kept', repr(key))}.kept.pkl"
    if path is not None and path.is_file():
        try:
            value = pickle.loads(path.read_bytes())
            phases.event("kept", what=what, source="loaded")
            return value
        except Exception:  # a torn or foreign file: compute it again and overwrite it
            pass
    value = compute()
    if path is not None:
        atomic_write_bytes(path, pickle.dumps(value))
    phases.event("kept", what=what, source="computed")
    return value


def _ready_path(key) -> Path | None:
    folder = programs_dir()
    return None if folder is None else folder / f"{digest('ready', repr(key))}.ready"


def programs_ready(key) -> bool:
    """Whether a process of this code marked every program of ``key`` (a solve's structure and options) saved
    (:func:`mark_programs_ready`): a later solve of that key then loads them in seconds instead of tracing."""
    path = _ready_path(key)
    return path is not None and path.is_file()


def mark_programs_ready(key) -> None:
    """Say that every program a solve of ``key`` needs is saved (a no-op while the cache is off)."""
    from cheetah_jax.io import atomic_write_bytes

    path = _ready_path(key)
    if path is not None:
        atomic_write_bytes(path, repr(key).encode())


class SavedProgram:
    """A compiled program of flattened arguments, called with the arguments' tree as they were when saved."""

    def __init__(self, compiled, in_tree, out_tree):
        self.compiled, self.in_tree, self.out_tree = compiled, in_tree, out_tree

    def __call__(self, *args):
        import jax

        leaves, tree = jax.tree.flatten(args)
        if tree != self.in_tree:
            raise TypeError(f"arguments of tree {tree} given to a program compiled for {self.in_tree}")
        return jax.tree.unflatten(self.out_tree, self.compiled(*leaves))


def _export(jitted, args: tuple, static: dict):
    """``jitted`` traced and lowered for ``args`` as a function of their leaves: (Exported, output tree)."""
    import jax

    leaves, in_tree = jax.tree.flatten(args)
    out_tree = []

    def flat(*leaves):
        out = jitted(*jax.tree.unflatten(in_tree, leaves), **static)
        out_leaves, tree = jax.tree.flatten(out)
        out_tree.append(tree)
        return out_leaves

    exported = jax.export.export(jax.jit(flat))(*leaves)
    return exported, out_tree[0]


def _load(path: Path | None):
    """The (Exported, output tree) saved at ``path``, or None (no file, or one this JAX cannot read)."""
    import jax

    if path is None or not path.is_file():
        return None
    try:
        saved = pickle.loads(path.read_bytes())
        return jax.export.deserialize(bytearray(saved["exported"])), saved["out_tree"]
    except Exception:  # a file of another JAX version or a torn copy: trace again and overwrite it
        return None


def compile_once(key, jitted, args: tuple, what: str, **static) -> tuple[object, float]:
    """``jitted`` compiled for ``args`` once per ``key`` in this process (hashable: it must name everything the
    compiled program depends on besides the arguments' shapes), from its saved program when one exists, else
    traced, lowered and saved; with a line before and after on the ``cheetah_jax`` log (a first compile can take
    a minute: the user should know what the wait is). Returns it and the seconds it took (0 when this process
    had it already). Tracing and lowering, and compiling (or loading from the cache), are recorded as phases."""
    from cheetah_jax import phases

    if key in _COMPILED:
        _COMPILED[key] = _COMPILED.pop(key)  # most recently used last
        phases.event("program", what=what, source="in process")
        return _COMPILED[key], 0.0
    while len(_COMPILED) >= MAX_COMPILED:
        del _COMPILED[next(iter(_COMPILED))]
    import logging
    import time

    import jax

    from cheetah_jax.io import atomic_write_bytes

    log = logging.getLogger("cheetah_jax.compilation")
    leaves, in_tree = jax.tree.flatten(args)
    folder = programs_dir()
    path = None if folder is None else folder / f"{program_digest(key, leaves, in_tree)}.pkl"
    started = time.perf_counter()
    saved = _load(path)
    if saved is None:
        kept = " (kept for next time)" if path is not None else ""
        log.info("compiling %s ...%s", what, kept)
        exported, out_tree = _export(jitted, args, static)
        if path is not None:
            atomic_write_bytes(path, pickle.dumps({"exported": bytes(exported.serialize()), "out_tree": out_tree,
                                                   "what": what}))
        phases.record("tracing and lowering", time.perf_counter() - started, what)
    else:
        exported, out_tree = saved
    loaded = time.perf_counter()
    _count_cache_hits()
    hits = _CACHE_HITS["count"]
    compiled = _compile_kept(jax.jit(exported.call).lower(*leaves))
    phases.record("compile or cache load", time.perf_counter() - loaded, what)
    phases.event("program", what=what, source="traced" if saved is None else "loaded",
                 executable="cache" if _CACHE_HITS["count"] > hits else "compiled")
    _COMPILED[key] = SavedProgram(compiled, in_tree, out_tree)
    elapsed = time.perf_counter() - started
    log.info("%s %s in %.1f s", "compiled" if saved is None else "loaded", what, elapsed)
    return _COMPILED[key], elapsed


def _compile_kept(lowered):
    """``lowered.compile()`` with its executable written to the persistent cache whatever its compile time.

    The cache keeps only executables that took ``jax_persistent_cache_min_compile_time_secs`` to compile (0.5 s
    here, so that op-by-op JAX does not fill it). A program of :func:`compile_once` is worth keeping even when it
    compiled faster: the relaxed planner's contact gradient compiles in about 0.3 s on a quiet machine, under the
    threshold, and so was compiled again in every process, while on a loaded one it crossed it and was kept."""
    import jax

    threshold = jax.config.jax_persistent_cache_min_compile_time_secs
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    try:
        return lowered.compile()
    finally:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", threshold)


_CACHE_HITS = {"count": 0}


@functools.cache
def _count_cache_hits() -> None:
    """From now on, count the executables the persistent compilation cache serves (JAX's monitoring events)."""
    import jax

    def count(event, **_):
        if event == "/jax/compilation_cache/cache_hits":
            _CACHE_HITS["count"] += 1

    jax.monitoring.register_event_listener(count)
