"""Sparse Jacobians by column colouring, and damped least squares on them by preconditioned CGLS.

The program's rows are local in time (each touches at most a few knots), so its Jacobian ``J`` (m x n) has a
handful of nonzeros per row. Columns that never share a row can be probed by one forward-mode product: with a
colouring ``colour(j)`` of the columns (greedy, on the host, from the structural pattern), ``J S`` with
``S[j, k] = [colour(j) = k]`` costs one ``jvp`` per colour instead of one per column, and
``J[i, j] = (J S)[i, colour(j)]`` for every structural nonzero (Curtis, Powell & Reid 1974).

:func:`least_squares_step` then solves ``min ||J d + r||^2 + damping ||d||^2`` by conjugate gradients on the
normal equations (CGLS) with a Jacobi preconditioner, using only sparse products with the nonzeros.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass(frozen=True, eq=False)
class Pattern:
    """Hashed by identity, so that it can be a static argument of ``jit``; build it once per structure."""

    rows: np.ndarray  # (nnz,) row of each structural nonzero
    cols: np.ndarray  # (nnz,) column of each structural nonzero
    colours: np.ndarray  # (n,) colour of each column
    n_colours: int
    shape: tuple[int, int]


def jacobian_pattern(fun, x: np.ndarray, seed: int = 0) -> Pattern:
    """Structural nonzeros of ``jacobian(fun)`` from its values at two random points near ``x`` (host side)."""
    rng = np.random.default_rng(seed)
    jac = jax.jit(jax.jacfwd(fun))
    nonzero = np.zeros((), bool)
    for _ in range(2):
        probe = np.asarray(x) + 0.1 * rng.standard_normal(np.shape(x))
        nonzero = nonzero | (np.asarray(jac(jnp.asarray(probe))) != 0)
    rows, cols = np.nonzero(nonzero)
    colours, n_colours = _greedy_colouring(nonzero)
    return Pattern(rows, cols, colours, n_colours, nonzero.shape)


def _greedy_colouring(nonzero: np.ndarray) -> tuple[np.ndarray, int]:
    """Colour columns so that no two columns of one colour share a row (largest degree first)."""
    n = nonzero.shape[1]
    col_rows = [np.flatnonzero(nonzero[:, j]) for j in range(n)]
    colours = np.full(n, -1)
    row_colours: list[set[int]] = [set() for _ in range(nonzero.shape[0])]
    for j in sorted(range(n), key=lambda j: -len(col_rows[j])):
        used = set().union(*(row_colours[i] for i in col_rows[j])) if len(col_rows[j]) else set()
        colour = next(k for k in range(n + 1) if k not in used)
        colours[j] = colour
        for i in col_rows[j]:
            row_colours[i].add(colour)
    return colours, int(colours.max()) + 1 if n else 0


def jacobian_values(fun, x, pattern: Pattern):
    """The structural nonzeros of ``jacobian(fun)(x)``, (nnz,), from ``n_colours`` forward products."""
    seeds = jax.nn.one_hot(pattern.colours, pattern.n_colours, dtype=x.dtype)  # (n, colours)
    probes = jax.vmap(lambda s: jax.jvp(fun, (x,), (s,))[1], in_axes=1, out_axes=1)(seeds)  # (m, colours)
    return probes[pattern.rows, pattern.colours[pattern.cols]]


def products(values, pattern: Pattern):
    """``(d -> J d, w -> J^T w)`` for the sparse ``J`` with these nonzeros."""
    m, n = pattern.shape

    def jmul(d):
        return jax.ops.segment_sum(values * d[pattern.cols], pattern.rows, num_segments=m)

    def jtmul(w):
        return jax.ops.segment_sum(values * w[pattern.rows], pattern.cols, num_segments=n)

    return jmul, jtmul


def conjugate_gradient(matvec, b, precondition, iterations: int):
    """Preconditioned CG on an SPD ``matvec`` for a fixed number of ``iterations`` (from 0)."""
    d = jnp.zeros_like(b)
    z = precondition * b
    rz = jnp.dot(b, z)

    def body(carry, _):
        d, res, p, rz = carry
        q = matvec(p)
        pq = jnp.dot(p, q)
        alpha = jnp.where(pq > 0, rz / jnp.where(pq > 0, pq, 1.0), 0.0)
        d = d + alpha * p
        res = res - alpha * q
        z = precondition * res
        rz_new = jnp.dot(res, z)
        beta = jnp.where(rz > 0, rz_new / jnp.where(rz > 0, rz, 1.0), 0.0)
        return (d, res, z + beta * p, rz_new), None

    (d, *_), _ = jax.lax.scan(body, (d, b, z, rz), None, length=iterations)
    return d


def least_squares_step(values, pattern: Pattern, r, damping: float, iterations: int):
    """``argmin_d ||J d + r||^2 + damping ||d||^2`` by Jacobi-preconditioned CGLS (``iterations`` steps)."""
    jmul, jtmul = products(values, pattern)
    diag = jax.ops.segment_sum(values ** 2, pattern.cols, num_segments=pattern.shape[1]) + damping
    return conjugate_gradient(lambda d: jtmul(jmul(d)) + damping * d, -jtmul(r), 1.0 / diag, iterations)
