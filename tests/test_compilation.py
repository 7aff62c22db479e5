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
