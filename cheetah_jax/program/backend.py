"""Array backends the one program definition is evaluated with.

Every residual, the cost and the terrain are written with NumPy-style broadcasting plus the few functions a
:class:`Backend` carries (``abs`` for the piecewise-linear terrain of foothold regions). The same code then runs on
float64 NumPy arrays (the verifier), on JAX arrays (the relaxed planner, jitted and differentiated), and on NumPy
*object* arrays of symbolic scalars (CasADi ``SX`` for Ipopt/Bonmin, PySCIPOpt expressions for SCIP), which is how
the exact solvers receive the very same rows.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass(frozen=True)
class Backend:
    name: str
    sin: Callable
    cos: Callable
    abs: Callable
    stack: Callable
    concatenate: Callable
    asarray: Callable


NUMPY = Backend("numpy", np.sin, np.cos, np.abs, np.stack, np.concatenate, np.asarray)


def as_object_array(a) -> np.ndarray:
    """``a`` as a NumPy object array; a lone symbolic scalar becomes a 0-d array (never unpacked by NumPy)."""
    if isinstance(a, np.ndarray):
        return a.astype(object)
    if isinstance(a, (list, tuple)):
        out = np.empty(len(a), dtype=object)
        for i, item in enumerate(a):
            out[i] = item
        return out
    out = np.empty((), dtype=object)
    out[()] = a
    return out


def object_backend(sin: Callable, cos: Callable, name: str = "symbolic") -> Backend:
    """A backend over NumPy object arrays whose elements are symbolic scalars with ``+ - * /`` and ``abs()``."""
    return Backend(
        name, np.frompyfunc(sin, 1, 1), np.frompyfunc(cos, 1, 1), np.frompyfunc(abs, 1, 1),
        lambda arrays, axis=0: np.stack([as_object_array(a) for a in arrays], axis=axis),
        lambda arrays, axis=0: np.concatenate([as_object_array(a) for a in arrays], axis=axis),
        as_object_array,
    )


JAX = Backend("jax", jnp.sin, jnp.cos, jnp.abs, jnp.stack, jnp.concatenate, jnp.asarray)
