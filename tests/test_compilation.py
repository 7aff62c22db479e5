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
