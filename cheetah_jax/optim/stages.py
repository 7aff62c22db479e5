"""Stage structure of an NLP: which knot every variable and constraint row belongs to, and its derivatives
as blocks of a :class:`~cheetah_jax.optim.kkt_banded.BandedMatrix`.

The variables ``x`` are ordered by stage: ``S`` stages of ``b`` variables each, then ``g`` global variables,
``x = [x_0, ..., x_{S-1}, x_glob]``. A constraint row may touch one stage ``k``, or the two neighbours ``k``
and ``k + 1``, and any globals; it is assigned to its first stage (rows touching only globals form the global
group). Then

* the Jacobian is found by ``2 b + g`` forward products: columns of stages of equal parity never share a row,
  so one seed probes stage ``k``'s column ``j`` for every even (odd) ``k`` at once (Curtis-Powell-Reid);
* the Hessian of the Lagrangian couples stage ``k`` only with ``k - 1``, ``k``, ``k + 1`` and the globals,
  so ``3 b + g`` Hessian-vector products (stage index mod 3) recover all its blocks;
* ``J^T diag(w) J`` is assembled from per-stage row blocks: a stage's rows contribute to ``D_k``, ``D_{k+1}``,
  ``O_k`` and the border, so the condensed Newton matrix stays block tridiagonal with a border.

:func:`analyse` finds the row assignment from the structural Jacobian on the host, once per program
structure, and refuses a program whose rows reach further than one stage (e.g. a periodic boundary
condition tying the first knot to the last).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cheetah_jax.optim.kkt_banded import BandedMatrix


@dataclasses.dataclass(frozen=True, eq=False)
class StageStructure:
    """Hashed by identity, so it can be a static argument of ``jit``; build it once per structure."""

    n_stages: int  # S
    stage_size: int  # b
    n_globals: int  # g
    n_rows: int  # m, all constraint rows (equalities then inequalities)
    stage_rows: np.ndarray  # (S, R) rows assigned to each stage, padded with the index m (a zero row)
    global_rows: np.ndarray  # (Rg,) rows touching only globals, padded with m

    @property
    def n_vars(self) -> int:
        return self.n_stages * self.stage_size + self.n_globals


def analyse(constraints, x: np.ndarray, n_stages: int, stage_size: int, n_globals: int, seed: int = 0
            ) -> StageStructure:
    """Assign every row of ``constraints(x)`` to a stage from the structural Jacobian at two random points."""
    rng = np.random.default_rng(seed)
    jac = jax.jit(jax.jacfwd(constraints))
    nonzero = None
    for _ in range(2):
        probe = np.asarray(x) + 0.1 * rng.standard_normal(np.shape(x))
        nz = np.asarray(jac(jnp.asarray(probe))) != 0
        nonzero = nz if nonzero is None else nonzero | nz
    n_rows = nonzero.shape[0]
    stage_of_var = np.arange(n_stages * stage_size) // stage_size
    per_stage: list[list[int]] = [[] for _ in range(n_stages)]
    global_rows: list[int] = []
    for row in range(n_rows):
        stages = stage_of_var[np.flatnonzero(nonzero[row, :n_stages * stage_size])]
        if stages.size == 0:
            global_rows.append(row)
            continue
        if stages.max() - stages.min() > 1:
            raise ValueError(f"constraint row {row} touches stages {stages.min()} and {stages.max()}: the banded "
                             "factorisation needs every row within two neighbouring stages (a periodic boundary "
                             "condition needs its first knot carried as a global variable)")
        per_stage[stages.min()].append(row)
    width = max(1, max(len(rows) for rows in per_stage))
    stage_rows = np.full((n_stages, width), n_rows)
    for k, rows in enumerate(per_stage):
        stage_rows[k, :len(rows)] = rows
    glob = np.full(max(1, len(global_rows)), n_rows)
    glob[:len(global_rows)] = global_rows
    return StageStructure(n_stages, stage_size, n_globals, n_rows, stage_rows, glob)


def _seeds(structure: StageStructure, period: int) -> jnp.ndarray:
    """Seed vectors (period * b + g, n): seed (p, j) is 1 at column j of every stage k with k mod period = p."""
    s, b, g = structure.n_stages, structure.stage_size, structure.n_globals
    seeds = np.zeros((period * b + g, structure.n_vars))
    for k in range(s):
        seeds[(k % period) * b + np.arange(b), k * b + np.arange(b)] = 1.0
    seeds[period * b + np.arange(g), s * b + np.arange(g)] = 1.0
    return jnp.asarray(seeds)


def _stage_columns(structure: StageStructure, period: int, shift: int) -> np.ndarray:
    """(S, b) compressed column holding stage k + shift's variables."""
    k = np.arange(structure.n_stages) + shift
    return ((k % period) * structure.stage_size)[:, None] + np.arange(structure.stage_size)[None, :]


class JacobianBlocks(NamedTuple):
    here: jnp.ndarray  # (S, R, b) d rows(stage k) / d x_k
    next: jnp.ndarray  # (S, R, b) d rows(stage k) / d x_{k+1} (zero for the last stage)
    globals: jnp.ndarray  # (S, R, g) d rows(stage k) / d x_glob
    global_rows: jnp.ndarray  # (Rg, g) d rows(global) / d x_glob


def jacobian_blocks(structure: StageStructure, constraints, x) -> tuple[jnp.ndarray, JacobianBlocks]:
    """Constraint values ``c(x)`` (m,) and the Jacobian's blocks, by ``2 b + g`` forward products."""
    b = structure.stage_size
    values, linear = jax.linearize(constraints, x)
    compressed = jax.vmap(linear)(_seeds(structure, 2)).T  # (m, 2b + g)
    padded = jnp.concatenate([compressed, jnp.zeros((1, compressed.shape[1]), compressed.dtype)])
    rows = padded[structure.stage_rows]  # (S, R, 2b + g)
    here = jnp.take_along_axis(rows, _stage_columns(structure, 2, 0)[:, None, :], axis=2)
    nxt = jnp.take_along_axis(rows, _stage_columns(structure, 2, 1)[:, None, :], axis=2)
    nxt = nxt.at[-1].set(0.0)
    return values, JacobianBlocks(here, nxt, rows[..., 2 * b:], padded[structure.global_rows][:, 2 * b:])


def hessian_blocks(structure: StageStructure, lagrangian_gradient, x) -> BandedMatrix:
    """The Hessian of the Lagrangian as banded blocks, by ``3 b + g`` products of its gradient's derivative."""
    s, b = structure.n_stages, structure.stage_size
    _, linear = jax.linearize(lagrangian_gradient, x)
    compressed = jax.vmap(linear)(_seeds(structure, 3)).T  # (n, 3b + g): H times the seeds
    per_stage = compressed[:s * b].reshape(s, b, -1)
    diag = jnp.take_along_axis(per_stage, _stage_columns(structure, 3, 0)[:, None, :], axis=2)
    off = jnp.take_along_axis(per_stage, _stage_columns(structure, 3, 1)[:, None, :], axis=2)
    corner = compressed[s * b:, 3 * b:]
    return BandedMatrix(0.5 * (diag + jnp.swapaxes(diag, 1, 2)), off.at[-1].set(0.0), per_stage[..., 3 * b:],
                        0.5 * (corner + corner.T))


def add_normal_matrix(m: BandedMatrix, structure: StageStructure, jac: JacobianBlocks, weights) -> BandedMatrix:
    """``m + J^T diag(weights) J`` with ``J`` given by its blocks and ``weights`` one per row (m,)."""
    w = jnp.concatenate([weights, jnp.zeros(1, weights.dtype)])
    w_stage, w_glob = w[structure.stage_rows], w[structure.global_rows]
    a, nxt, glo = jac.here, jac.next, jac.globals
    wa, wn = w_stage[..., None] * a, w_stage[..., None] * nxt
    here = jnp.einsum("kri,krj->kij", a, wa)
    there = jnp.einsum("kri,krj->kij", nxt, wn)  # lands on D_{k+1}
    diag = here + jnp.concatenate([jnp.zeros_like(there[:1]), there[:-1]])
    off = jnp.einsum("kri,krj->kij", wa, nxt)
    border_here = jnp.einsum("kri,krg->kig", wa, glo)
    border_there = jnp.einsum("kri,krg->kig", wn, glo)
    border = border_here + jnp.concatenate([jnp.zeros_like(border_there[:1]), border_there[:-1]])
    corner = jnp.einsum("krg,kr,krh->gh", glo, w_stage, glo) + jac.global_rows.T @ (w_glob[:, None] * jac.global_rows)
    return BandedMatrix(m.diag + diag, m.off + off, m.border + border, m.corner + corner)
