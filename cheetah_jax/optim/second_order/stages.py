"""Stage structure of an NLP: which knot every variable and constraint row belongs to, and its derivatives
as blocks of a :class:`~cheetah_jax.optim.second_order.kkt_banded.BandedMatrix`.

The variables ``x`` are ordered by stage: ``S`` stages of ``b`` variables each, then ``g`` global variables,
``x = [x_0, ..., x_{S-1}, x_glob]``. A constraint row may touch one stage ``k``, or the two neighbours ``k``
and ``k + 1``, and any globals; it is assigned to its first stage (rows touching only globals form the global
group). Derivatives are probed by compressed forward products (Curtis, Powell & Reid 1974): a seed sums
several columns that never meet in one row, and the structural pattern (found on the host) tells which
column each compressed entry belongs to.

* **Jacobian.** A seed ``(p, class)`` sums column ``j`` of every stage ``k`` with ``k mod 2 = p`` and ``j`` in
  a colour class; classes are a greedy colouring of the stage columns over every row's own-stage and
  next-stage pattern. ``2 n_colours + g`` products instead of ``n``.
* **Hessian of the Lagrangian.** It couples stage ``k`` with at most ``k - 1, k, k + 1`` and the globals; when
  the pattern shows no coupling between stages at all (the Euler and trapezoidal transcriptions: every
  nonlinear term lives on one knot and the durations), one seed per colour class covers every stage
  (period 1), otherwise the stage index mod 3 separates neighbours (period 3).
* ``J^T diag(w) J`` is assembled from per-stage row blocks: a stage's rows contribute to ``D_k`` and the
  border, and the few rows that touch stage ``k + 1`` (the dynamics, stored first) also to ``D_{k+1}`` and
  ``O_k``, so the condensed Newton matrix keeps the banded pattern.

:func:`analyse` finds the row assignment, colourings and masks on the host, once per program structure, and
refuses a program whose rows reach further than one stage (e.g. a periodic boundary condition tying the
first knot to the last, unless that knot is carried as a global).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cheetah_jax.optim.second_order.kkt_banded import BandedMatrix


@dataclasses.dataclass(frozen=True, eq=False)
class StageStructure:
    """Hashed by identity, so it can be a static argument of ``jit``; build it once per structure."""

    n_stages: int  # S
    stage_size: int  # b
    n_globals: int  # g
    n_rows: int  # m, all constraint rows (equalities then inequalities)
    stage_rows: np.ndarray  # (S, R) rows assigned to each stage, those touching stage k + 1 first, padded with m
    n_coupling_rows: int  # Rn: the first Rn slots of every stage hold all its rows that touch stage k + 1
    global_rows: np.ndarray  # (Rg,) rows touching only globals, padded with m
    jac_colours: np.ndarray  # (b,) colour class of each stage column for the Jacobian seeds
    jac_here: np.ndarray  # (S, R, b) structural pattern of d rows(stage k) / d x_k
    jac_next: np.ndarray  # (S, Rn, b) ... / d x_{k+1}, first Rn slots
    hess_period: int  # 1 (no coupling between stages) or 3
    hess_colours: np.ndarray  # (b,)
    hess_diag: np.ndarray  # (S, b, b) pattern of H[k, k]
    hess_off: np.ndarray  # (S, b, b) pattern of H[k, k+1]

    @property
    def n_vars(self) -> int:
        return self.n_stages * self.stage_size + self.n_globals


def _pattern(fun, x: np.ndarray, rng) -> np.ndarray:
    """Structural nonzeros of ``fun``'s matrix (Jacobian or Hessian) from its values at two random points."""
    nonzero = None
    for _ in range(2):
        probe = jnp.asarray(np.asarray(x) + 0.1 * rng.standard_normal(np.shape(x)))
        nz = np.asarray(fun(probe)) != 0
        nonzero = nz if nonzero is None else nonzero | nz
    return nonzero


def _greedy_colouring(pattern: np.ndarray) -> np.ndarray:
    """Colour the columns of ``pattern`` (rows x b) so that no row has two nonzeros of one colour."""
    colours = np.full(pattern.shape[1], -1)
    for j in np.argsort(-pattern.sum(axis=0), kind="stable"):
        rows = pattern[:, j]
        used = set(colours[np.flatnonzero(pattern[rows].any(axis=0) & (colours >= 0))])
        colours[j] = next(c for c in range(pattern.shape[1] + 1) if c not in used)
    return colours


def analyse(objective, constraints, x: np.ndarray, n_stages: int, stage_size: int, n_globals: int,
            seed: int = 0) -> StageStructure:
    """Row assignment, colourings and patterns of ``constraints`` and of the Lagrangian (host side)."""
    rng = np.random.default_rng(seed)
    s, b = n_stages, stage_size
    nonzero = _pattern(jax.jit(jax.jacfwd(constraints)), x, rng)
    n_rows = nonzero.shape[0]
    weights = jnp.asarray(rng.standard_normal(n_rows))
    hess = _pattern(jax.jit(jax.hessian(lambda z: objective(z) + jnp.dot(weights, constraints(z)))), x, rng)

    stage_of_var = np.arange(s * b) // b
    per_stage: list[list[int]] = [[] for _ in range(s)]
    global_rows: list[int] = []
    for row in range(n_rows):
        touched = stage_of_var[np.flatnonzero(nonzero[row, :s * b])]
        if touched.size == 0:
            global_rows.append(row)
            continue
        if touched.max() - touched.min() > 1:
            raise ValueError(f"constraint row {row} touches stages {touched.min()} and {touched.max()}: the banded "
                             "factorisation needs every row within two neighbouring stages (a periodic boundary "
                             "condition needs its first knot carried as a global variable)")
        per_stage[touched.min()].append(row)
    couples = [[row for row in rows if nonzero[row, (k + 1) * b:(k + 2) * b].any()] for k, rows in enumerate(per_stage)]
    per_stage = [c + [row for row in rows if row not in set(c)] for c, rows in zip(couples, per_stage)]
    n_coupling = max(1, max(len(c) for c in couples))
    width = max(1, max(len(rows) for rows in per_stage))
    stage_rows = np.full((s, width), n_rows)
    for k, rows in enumerate(per_stage):
        stage_rows[k, :len(rows)] = rows
    glob = np.full(max(1, len(global_rows)), n_rows)
    glob[:len(global_rows)] = global_rows

    padded = np.concatenate([nonzero[:, :s * b], np.zeros((1, s * b), bool)]).reshape(n_rows + 1, s, b)
    k = np.arange(s)[:, None]
    jac_here = padded[stage_rows, k]  # (S, R, b)
    jac_next = np.where((k + 1 < s)[..., None], padded[stage_rows[:, :n_coupling], np.minimum(k + 1, s - 1)], False)
    jac_colours = _greedy_colouring(np.concatenate([jac_here.reshape(-1, b), jac_next.reshape(-1, b)]))

    blocks = hess[:s * b, :s * b].reshape(s, b, s, b)
    hess_diag = blocks[np.arange(s), :, np.arange(s), :]  # (S, b, b)
    hess_off = np.zeros_like(hess_diag)
    hess_off[:-1] = blocks[np.arange(s - 1), :, np.arange(1, s), :]
    coupled = hess_off.any()
    rows_seen = [hess_diag.reshape(-1, b)] + ([hess_off.reshape(-1, b), np.swapaxes(hess_off, 1, 2).reshape(-1, b)]
                                             if coupled else [])
    return StageStructure(s, b, n_globals, n_rows, stage_rows, n_coupling, glob, jac_colours, jac_here, jac_next,
                          3 if coupled else 1, _greedy_colouring(np.concatenate(rows_seen)), hess_diag, hess_off)


def _seeds(structure: StageStructure, period: int, colours: np.ndarray) -> jnp.ndarray:
    """Seeds (period * n_colours + g, n): seed (p, c) sums column j of stage k when k mod period = p, colour c."""
    s, b, g = structure.n_stages, structure.stage_size, structure.n_globals
    n_colours = int(colours.max()) + 1
    seeds = np.zeros((period * n_colours + g, structure.n_vars))
    for k in range(s):
        seeds[(k % period) * n_colours + colours, k * b + np.arange(b)] = 1.0
    seeds[period * n_colours + np.arange(g), s * b + np.arange(g)] = 1.0
    return jnp.asarray(seeds)


def _seed_of(structure: StageStructure, period: int, colours: np.ndarray, shift: int) -> np.ndarray:
    """(S, b) the seed that probes column j of stage k + shift."""
    k = np.arange(structure.n_stages) + shift
    return ((k % period) * (int(colours.max()) + 1))[:, None] + colours[None, :]


class JacobianBlocks(NamedTuple):
    here: jnp.ndarray  # (S, R, b) d rows(stage k) / d x_k
    next: jnp.ndarray  # (S, Rn, b) d rows(stage k, first Rn slots) / d x_{k+1} (zero for the last stage)
    globals: jnp.ndarray  # (S, R, g) d rows(stage k) / d x_glob
    global_rows: jnp.ndarray  # (Rg, g) d rows(global) / d x_glob


def jacobian_blocks(structure: StageStructure, constraints, x) -> tuple[jnp.ndarray, JacobianBlocks]:
    """Constraint values ``c(x)`` (m,) and the Jacobian's blocks, by ``2 n_colours + g`` forward products."""
    colours = structure.jac_colours
    n_seed = 2 * (int(colours.max()) + 1)
    values, linear = jax.linearize(constraints, x)
    compressed = jax.vmap(linear)(_seeds(structure, 2, colours)).T  # (m, n_seeds)
    padded = jnp.concatenate([compressed, jnp.zeros((1, compressed.shape[1]), compressed.dtype)])
    rows = padded[structure.stage_rows]  # (S, R, n_seeds)
    here = jnp.take_along_axis(rows, _seed_of(structure, 2, colours, 0)[:, None, :], axis=2)
    nxt = jnp.take_along_axis(rows[:, :structure.n_coupling_rows], _seed_of(structure, 2, colours, 1)[:, None, :],
                              axis=2)
    return values, JacobianBlocks(jnp.where(structure.jac_here, here, 0.0), jnp.where(structure.jac_next, nxt, 0.0),
                                  rows[..., n_seed:], padded[structure.global_rows][:, n_seed:])


def hessian_blocks(structure: StageStructure, lagrangian_gradient, x) -> BandedMatrix:
    """The Hessian of the Lagrangian as banded blocks, by compressed products of its gradient's derivative."""
    s, b = structure.n_stages, structure.stage_size
    period, colours = structure.hess_period, structure.hess_colours
    n_seed = period * (int(colours.max()) + 1)
    _, linear = jax.linearize(lagrangian_gradient, x)
    compressed = jax.vmap(linear)(_seeds(structure, period, colours)).T  # (n, n_seeds): H times the seeds
    per_stage = compressed[:s * b].reshape(s, b, -1)
    diag = jnp.take_along_axis(per_stage, _seed_of(structure, period, colours, 0)[:, None, :], axis=2)
    diag = jnp.where(structure.hess_diag, diag, 0.0)
    if period == 1:
        off = jnp.zeros_like(diag)
    else:
        off = jnp.take_along_axis(per_stage, _seed_of(structure, period, colours, 1)[:, None, :], axis=2)
        off = jnp.where(structure.hess_off, off, 0.0)
    corner = compressed[s * b:, n_seed:]
    return BandedMatrix(0.5 * (diag + jnp.swapaxes(diag, 1, 2)), off, per_stage[..., n_seed:],
                        0.5 * (corner + corner.T))


def add_normal_matrix(m: BandedMatrix, structure: StageStructure, jac: JacobianBlocks, weights) -> BandedMatrix:
    """``m + J^T diag(weights) J`` with ``J`` given by its blocks and ``weights`` one per row (m,)."""
    b, rn = structure.stage_size, structure.n_coupling_rows
    w = jnp.concatenate([weights, jnp.zeros(1, weights.dtype)])
    w_stage, w_glob = w[structure.stage_rows], w[structure.global_rows]
    own = jnp.concatenate([jac.here, jac.globals], axis=2)  # (S, R, b + g)
    own_prod = jnp.einsum("kri,krj->kij", own, w_stage[..., None] * own)
    coupled = jnp.concatenate([jac.here[:, :rn], jac.next, jac.globals[:, :rn]], axis=2)  # (S, Rn, 2b + g)
    weighted = w_stage[:, :rn, None] * coupled
    next_prod = jnp.einsum("kri,krj->kij", coupled[..., b:], weighted[..., b:])  # (next, glob) x (next, glob)
    off = jnp.einsum("kri,krj->kij", coupled[..., :b], weighted[..., b:2 * b])
    shift = lambda a: jnp.concatenate([jnp.zeros_like(a[:1]), a[:-1]])  # noqa: E731 - stage k's rows onto k + 1
    diag = own_prod[:, :b, :b] + shift(next_prod[:, :b, :b])
    border = own_prod[:, :b, b:] + shift(next_prod[:, :b, b:])
    corner = own_prod[:, b:, b:].sum(axis=0) + jac.global_rows.T @ (w_glob[:, None] * jac.global_rows)
    return BandedMatrix(m.diag + diag, m.off + off, m.border + border, m.corner + corner)


def _slot_of_row(structure: StageStructure) -> np.ndarray:
    """(m,) position of every row in the concatenation [stage slots (S R), global slots (Rg)]."""
    flat = np.concatenate([structure.stage_rows.ravel(), structure.global_rows])
    position = np.empty(structure.n_rows, int)
    real = flat < structure.n_rows
    position[flat[real]] = np.flatnonzero(real)
    return position


def jacobian_times(structure: StageStructure, jac: JacobianBlocks, v) -> jnp.ndarray:
    """``J v`` (m,) from the blocks, ``v`` (n,) in stage order."""
    s, b, rn = structure.n_stages, structure.stage_size, structure.n_coupling_rows
    v_stage, v_glob = v[:s * b].reshape(s, b), v[s * b:]
    slots = jnp.einsum("krb,kb->kr", jac.here, v_stage) + jac.globals @ v_glob
    slots = slots.at[:, :rn].add(jnp.einsum("krb,kb->kr", jac.next,
                                            jnp.concatenate([v_stage[1:], jnp.zeros_like(v_stage[:1])])))
    return jnp.concatenate([slots.ravel(), jac.global_rows @ v_glob])[_slot_of_row(structure)]


def jacobian_transpose_times(structure: StageStructure, jac: JacobianBlocks, u) -> jnp.ndarray:
    """``J^T u`` (n,) in stage order from the blocks, ``u`` (m,) one per row."""
    rn = structure.n_coupling_rows
    padded = jnp.concatenate([u, jnp.zeros(1, u.dtype)])
    u_stage, u_glob = padded[structure.stage_rows], padded[structure.global_rows]
    here = jnp.einsum("krb,kr->kb", jac.here, u_stage)
    there = jnp.einsum("krb,kr->kb", jac.next, u_stage[:, :rn])  # lands on stage k + 1
    stage_part = here + jnp.concatenate([jnp.zeros_like(there[:1]), there[:-1]])
    glob = jnp.einsum("krg,kr->g", jac.globals, u_stage) + jac.global_rows.T @ u_glob
    return jnp.concatenate([stage_part.ravel(), glob])
