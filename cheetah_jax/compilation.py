"""JAX's persistent compilation cache, on by default for every command.

Compiling the relaxed program or a Brax environment takes from seconds to over a minute; with the cache a second
process with the same program structure loads the compiled XLA executable from disk instead. The folder is
``$CHEETAH_JAX_CACHE`` if set (``off`` turns the cache off), else ``~/.cache/cheetah_jax/jax``.
"""

from __future__ import annotations

import os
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
#: of memory keeping all of them. A dropped one is reloaded from the persistent cache when needed again.
MAX_COMPILED = 24
_COMPILED: dict[object, object] = {}


def compile_once(key, jitted, args: tuple, what: str, **static) -> tuple[object, float]:
    """``jitted`` lowered and compiled for ``args`` once per ``key`` in this process (hashable: it must name
    everything the compiled program depends on), with a line before and after on the ``cheetah_jax`` log (a
    first compile can take a minute: the user should know what the wait is); returns it and the seconds the
    compile took (0 when this process had it already)."""
    if key in _COMPILED:
        _COMPILED[key] = _COMPILED.pop(key)  # most recently used last
        return _COMPILED[key], 0.0
    while len(_COMPILED) >= MAX_COMPILED:
        del _COMPILED[next(iter(_COMPILED))]
    import logging
    import time

    import jax

    log = logging.getLogger("cheetah_jax.compilation")
    cached = " (kept in the compilation cache for next time)" if jax.config.jax_compilation_cache_dir else ""
    log.info("compiling %s ...%s", what, cached)
    started = time.perf_counter()
    _COMPILED[key] = jitted.lower(*args, **static).compile()
    elapsed = time.perf_counter() - started
    log.info("compiled in %.1f s", elapsed)
    return _COMPILED[key], elapsed
