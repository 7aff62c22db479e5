"""Independent compiled calls on threads (cheetah_jax.threads): the order of the calls' results, and JAX's 64-bit
mode of the caller inside the threads."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cheetah_jax import threads


def test_results_come_in_the_items_order_with_the_callers_64_bit_mode():
    def call(i):
        return i, jnp.asarray(1.0).dtype

    with jax.enable_x64(True):
        results = threads.map_calls(call, range(8), 3)
    assert [i for i, _ in results] == list(range(8))
    assert all(dtype == jnp.float64 for _, dtype in results)


def test_zero_threads_means_one_per_core():
    assert threads.resolve(0) == threads.cores() >= 1
    assert threads.resolve(3) == 3
