"""The persistent compilation cache: on by default, moved or turned off by CHEETAH_JAX_CACHE."""

from __future__ import annotations

from cheetah_jax import compilation


def test_the_cache_folder_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv(compilation.CACHE_VARIABLE, raising=False)
    assert compilation.cache_dir() == compilation.DEFAULT_CACHE
    monkeypatch.setenv(compilation.CACHE_VARIABLE, str(tmp_path))
    assert compilation.cache_dir() == tmp_path
    monkeypatch.setenv(compilation.CACHE_VARIABLE, "OFF")
    assert compilation.cache_dir() is None and compilation.enable_compilation_cache() is None


def test_the_in_process_cache_keeps_the_most_recently_used_programs(monkeypatch):
    import jax
    import jax.numpy as jnp

    from cheetah_jax import compilation

    monkeypatch.setattr(compilation, "MAX_COMPILED", 2)
    monkeypatch.setattr(compilation, "_COMPILED", {})
    double = jax.jit(lambda x: 2 * x)
    for key in ("a", "b"):
        compilation.compile_once(key, double, (jnp.ones(3),), "a test function")
    compilation.compile_once("a", double, (jnp.ones(3),), "a test function")  # "a" used again: "b" is oldest
    compilation.compile_once("c", double, (jnp.ones(3),), "a test function")
    assert list(compilation._COMPILED) == ["a", "c"]


# A process that compiles one small program and one kept analysis through compile_once/kept, printing the events.
SECOND_PROCESS = """
import json
import jax
import jax.numpy as jnp
from cheetah_jax import compilation, phases

compilation.enable_compilation_cache()
program, _ = compilation.compile_once(("a test program", 3), jax.jit(lambda x, pair: {"sum": x + pair[0] * pair[1]}),
                                      (jnp.arange(3.0), (jnp.ones(3), 2.0)), "a test program")
analysis = compilation.kept(("a test analysis",), lambda: {"rows": [1, 2]}, "a test analysis")
out = program(jnp.ones(3), (jnp.ones(3), 3.0))
print(json.dumps({"events": phases.TIMELINE.events, "sum": out["sum"].tolist(), "analysis": analysis,
                  "phases": sorted(phases.TIMELINE.totals())}))
"""


def run_process(cache: str) -> dict:
    import json
    import os
    import subprocess
    import sys

    env = dict(os.environ, **{compilation.CACHE_VARIABLE: cache})
    done = subprocess.run([sys.executable, "-c", SECOND_PROCESS], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_a_second_process_loads_the_saved_program_instead_of_tracing_it(tmp_path):
    first, second = run_process(str(tmp_path)), run_process(str(tmp_path))
    assert [(e["event"], e["source"]) for e in first["events"]] == [("program", "traced"), ("kept", "computed")]
    assert [(e["event"], e["source"]) for e in second["events"]] == [("program", "loaded"), ("kept", "loaded")]
    assert first["sum"] == second["sum"] == [4.0, 4.0, 4.0] and second["analysis"] == {"rows": [1, 2]}
    # the executable comes from the persistent cache though it compiled faster than the cache's threshold
    assert first["events"][0]["executable"] == "compiled" and second["events"][0]["executable"] == "cache"
    assert "tracing and lowering" in first["phases"] and "tracing and lowering" not in second["phases"]
    assert len(list((tmp_path / compilation.PROGRAMS).glob("*.pkl"))) == 2
    off = run_process("off")  # no cache: traced every time, nothing saved
    assert [e["source"] for e in off["events"]] == ["traced", "computed"]
