"""Cholesky of a symmetric block-tridiagonal matrix with a dense border, as a ``lax.scan`` over stages.

The interior point's condensed Newton matrix has this shape when the variables are ordered by stage (knot)
and the few global variables (phase durations) come last::

        [ D_0    O_0                      C_0 ]
        [ O_0^T  D_1    O_1               C_1 ]
    M = [        O_1^T  D_2   ...         C_2 ]      D_k, O_k: b x b,  C_k: b x g,  G: g x g
        [               ...   D_{S-1}   C_{S-1} ]
        [ C_0^T  C_1^T  ...   C_{S-1}^T   G   ]

Its Cholesky factor ``M = L L^T`` keeps the pattern (no fill outside it)::

    L_kk = chol(D_k - P_{k-1} P_{k-1}^T),          P_k = O_k^T L_kk^{-T}        (sub-diagonal block)
    R_k  = (C_k^T - R_{k-1} P_{k-1}^T) L_kk^{-T}                                  (border row, g x b)
    L_gg = chol(G - sum_k R_k R_k^T)                                              (Schur complement)

which costs ``O(S (b^3 + g b^2))`` instead of ``O((S b + g)^3)``. The factorisation succeeds (every block
Cholesky finite with a positive diagonal) exactly when ``M`` is positive definite, which is the interior
point's inertia test. :func:`to_dense` builds the full matrix, for tests only.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.scipy.linalg import solve_triangular


class BandedMatrix(NamedTuple):
    diag: jnp.ndarray  # (S, b, b) D_k
    off: jnp.ndarray  # (S, b, b) O_k = M[k, k+1]; the last one is ignored (zero)
    border: jnp.ndarray  # (S, b, g) C_k
    corner: jnp.ndarray  # (g, g) G


class BandedFactor(NamedTuple):
    diag: jnp.ndarray  # (S, b, b) L_kk (lower triangular)
    sub: jnp.ndarray  # (S, b, b) P_k = L[k+1, k]; the last one is zero
    border: jnp.ndarray  # (S, g, b) R_k = L[g, k]
    corner: jnp.ndarray  # (g, g) L_gg


def factor(m: BandedMatrix) -> tuple[BandedFactor, jnp.ndarray]:
    """Block Cholesky of ``m``; the flag is True when every pivot block was positive definite."""
    n_stages, b, _ = m.diag.shape
    g = m.corner.shape[0]
    last = jnp.arange(n_stages) == n_stages - 1
    off = jnp.where(last[:, None, None], 0.0, m.off)

    def stage(carry, inputs):
        sub_prev, border_prev = carry
        d, o, c = inputs
        lkk = jnp.linalg.cholesky(d - sub_prev @ sub_prev.T)
        both = solve_triangular(lkk, jnp.concatenate([o, c - sub_prev @ border_prev.T], axis=1), lower=True).T
        sub, border = both[:b], both[b:]  # O^T L^{-T} and (C^T - R_{k-1} P_{k-1}^T) L^{-T}
        return (sub, border), (lkk, sub, border)

    init = (jnp.zeros((b, b), m.diag.dtype), jnp.zeros((g, b), m.diag.dtype))
    _, (lkk, sub, border) = jax.lax.scan(stage, init, (m.diag, off, m.border))
    schur = m.corner - jnp.einsum("kgb,khb->gh", border, border)
    lgg = jnp.linalg.cholesky(schur)
    pivots = jnp.concatenate([jnp.diagonal(lkk, axis1=1, axis2=2).ravel(), jnp.diagonal(lgg)])
    ok = jnp.all(jnp.isfinite(lkk)) & jnp.all(jnp.isfinite(lgg)) & jnp.all(pivots > 0)
    return BandedFactor(lkk, sub, border, lgg), ok


def solve(f: BandedFactor, rhs_stages: jnp.ndarray, rhs_globals: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Solve ``M x = r`` with ``r = (rhs_stages (S, b), rhs_globals (g,))`` by two triangular sweeps."""
    b = rhs_stages.shape[1]

    def forward(y_prev, inputs):
        lkk, sub_prev, r = inputs
        y = solve_triangular(lkk, r - sub_prev @ y_prev, lower=True)
        return y, y

    sub_prev = jnp.concatenate([jnp.zeros_like(f.sub[:1]), f.sub[:-1]])
    _, y = jax.lax.scan(forward, jnp.zeros(b, rhs_stages.dtype), (f.diag, sub_prev, rhs_stages))
    y_g = solve_triangular(f.corner, rhs_globals - jnp.einsum("kgb,kb->g", f.border, y), lower=True)
    x_g = solve_triangular(f.corner.T, y_g, lower=False)

    def backward(x_next, inputs):
        lkk, sub, border, y_k = inputs
        x = solve_triangular(lkk.T, y_k - sub.T @ x_next - border.T @ x_g, lower=False)
        return x, x

    _, x = jax.lax.scan(backward, jnp.zeros(b, rhs_stages.dtype), (f.diag, f.sub, f.border, y), reverse=True)
    return x, x_g


def matvec(m: BandedMatrix, x_stages: jnp.ndarray, x_globals: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """``M x`` in the same split form (for iterative refinement and tests)."""
    n_stages = m.diag.shape[0]
    off = jnp.where((jnp.arange(n_stages) == n_stages - 1)[:, None, None], 0.0, m.off)
    upper = jnp.einsum("kij,kj->ki", off, jnp.concatenate([x_stages[1:], jnp.zeros_like(x_stages[:1])]))
    lower = jnp.einsum("kji,kj->ki", off, x_stages)
    lower = jnp.concatenate([jnp.zeros_like(lower[:1]), lower[:-1]])
    y = jnp.einsum("kij,kj->ki", m.diag, x_stages) + upper + lower + m.border @ x_globals
    y_g = jnp.einsum("kbg,kb->g", m.border, x_stages) + m.corner @ x_globals
    return y, y_g


def to_dense(m: BandedMatrix) -> jnp.ndarray:
    """The full ``(S b + g) x (S b + g)`` matrix (tests and small reference solves only)."""
    n_stages, b, _ = m.diag.shape
    g = m.corner.shape[0]
    n = n_stages * b
    dense = jnp.zeros((n + g, n + g), m.diag.dtype)
    for k in range(n_stages):
        rows = slice(k * b, (k + 1) * b)
        dense = dense.at[rows, rows].set(m.diag[k])
        dense = dense.at[rows, n:].set(m.border[k]).at[n:, rows].set(m.border[k].T)
        if k + 1 < n_stages:
            nxt = slice((k + 1) * b, (k + 2) * b)
            dense = dense.at[rows, nxt].set(m.off[k]).at[nxt, rows].set(m.off[k].T)
    return dense.at[n:, n:].set(m.corner)
