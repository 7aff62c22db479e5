"""Terrain: the ground height h(x) and its unit normal n(x), for any array backend.

Both solvers and the verifier only ever call :meth:`Terrain.height` and :meth:`Terrain.normal`, so a new
terrain is a new subclass and touches no solver code. Functions must be written with the backend's operations
only (``xp.sin``, ``xp.cos``, ``xp.abs``, arithmetic), so that they evaluate on NumPy/JAX arrays and on symbolic
scalars alike. The friction cone uses ``normal`` as in the seed's section 1.3.4.

**Foothold regions** (:class:`Regions`, stepping stones and gaps): regions ``r = 1..R``, each an interval
``[a_r, b_r]`` at height ``h_r``, in order with a gap between neighbours (``b_r < a_{r+1}``). A stance foot stands
on one region, chosen by binaries (:mod:`cheetah_jax.program.footholds`); ``height`` is the surface no foot may
pass below: ``h_r`` over region r and, across the gap after it, the straight riser from ``(b_r, h_r)`` to
``(a_{r+1}, h_{r+1})``,

    h(x) = h_1 + sum_{r<R} (h_{r+1} - h_r) ramp((x - b_r) / (a_{r+1} - b_r)),   ramp(t) = (1 + |t| - |t - 1|) / 2,

(``ramp`` is t clipped to [0, 1]); before the first and after the last region their heights extend. So a swing
foot never passes below a region it is over, and does not dip into a gap (conservative: a gap has no surface,
the riser is the simplest continuous bound that keeps the rows free of binaries). Regions are flat: n = (0, 1).

**Terrains are pytrees.** A slope's angle is a leaf (traced by JAX like the task's numbers, so one compiled
program serves every angle); what decides a program's rows is :attr:`Terrain.structure` (the kind, and a terrain
of regions its regions, which are static).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from cheetah_jax.config import TerrainConfig


def _trig(name: str, a):
    """``sin``, ``cos`` or ``tan`` of a number, a NumPy array or a (traced) JAX value."""
    if isinstance(a, (float, int)):
        return getattr(math, name)(a)
    if isinstance(a, np.ndarray | np.generic):
        return getattr(np, name)(a)
    import jax.numpy as jnp

    return getattr(jnp, name)(a)


@dataclasses.dataclass(frozen=True)
class Terrain:
    def height(self, x, xp):  # pragma: no cover - interface
        raise NotImplementedError

    def normal(self, x, xp):  # pragma: no cover - interface
        """(n_x, n_y), unit length, pointing out of the ground."""
        raise NotImplementedError

    @property
    def angle(self) -> float:
        """Inclination (rad) the body aligns with on this terrain (0 for flat ground)."""
        return 0.0

    @property
    def grade(self) -> float:
        """``tan(angle)``: a slope's rise per unit run (0 for flat ground and regions)."""
        return 0.0

    @property
    def sloped(self) -> bool:
        """Whether the ground height depends on x everywhere (a slope, whatever its angle): a standing foot's
        height is then a row, not a bound. Structural, unlike :attr:`angle`."""
        return False

    @property
    def structure(self) -> tuple:
        """What a compiled program depends on: the kind (and a terrain of regions its regions), not an angle."""
        return (type(self).__name__,)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Where ``height`` changes slope (it is linear between these)."""
        return ()

    @property
    def height_span(self) -> float:
        """Highest minus lowest ground of a terrain of steps (0 for planes: their rise is the slope's)."""
        return 0.0

    def height_range(self, lo, hi) -> tuple[np.ndarray, np.ndarray]:
        """Lowest and highest ``height`` over ``[lo, hi]`` (arrays broadcast): at the ends or a breakpoint inside."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        low = np.minimum(self.height(lo, np), self.height(hi, np))
        high = np.maximum(self.height(lo, np), self.height(hi, np))
        for x in self.breakpoints:
            inside = (lo < x) & (x < hi)
            low = np.where(inside, np.minimum(low, self.height(x, np)), low)
            high = np.where(inside, np.maximum(high, self.height(x, np)), high)
        return low, high


@dataclasses.dataclass(frozen=True)
class Flat(Terrain):
    def height(self, x, xp):
        return 0.0 * x

    def normal(self, x, xp):
        return 0.0 * x, 0.0 * x + 1.0


@dataclasses.dataclass(frozen=True)
class Slope(Terrain):
    """h(x) = tan(a) x, n = (-sin a, cos a); ``angle_rad`` may be traced."""

    angle_rad: float = 0.0

    def height(self, x, xp):
        return self.grade * x

    def normal(self, x, xp):
        return 0.0 * x - _trig("sin", self.angle_rad), 0.0 * x + _trig("cos", self.angle_rad)

    @property
    def angle(self) -> float:
        return self.angle_rad

    @property
    def grade(self) -> float:
        return _trig("tan", self.angle_rad)

    @property
    def sloped(self) -> bool:
        return True


@dataclasses.dataclass(frozen=True)
class Regions(Terrain):
    """Foothold regions ``(a_r, b_r, h_r)`` in order, gaps between them (see the module docstring)."""

    regions: tuple[tuple[float, float, float], ...]

    @property
    def starts(self) -> np.ndarray:
        return np.array([r[0] for r in self.regions])

    @property
    def ends(self) -> np.ndarray:
        return np.array([r[1] for r in self.regions])

    @property
    def heights(self) -> np.ndarray:
        return np.array([r[2] for r in self.regions])

    def height(self, x, xp):
        h = 0.0 * x + self.regions[0][2]
        for (_, end, low), (start, _, high) in zip(self.regions[:-1], self.regions[1:]):
            if high == low:
                continue  # a level gap: no riser (and no kink for the solvers)
            t = (x - end) / (start - end)
            h = h + (high - low) * 0.5 * (1.0 + xp.abs(t) - xp.abs(t - 1.0))
        return h

    def normal(self, x, xp):
        return 0.0 * x, 0.0 * x + 1.0

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return tuple(x for a, b, _ in self.regions for x in (a, b))

    @property
    def height_span(self) -> float:
        return float(self.heights.max() - self.heights.min())

    @property
    def structure(self) -> tuple:
        return ("Regions", self.regions)

    def distance(self, x) -> np.ndarray:
        """Distance from each x to every region (..., R): 0 inside it."""
        x = np.asarray(x, float)[..., None]
        return np.maximum(self.starts - x, 0.0) + np.maximum(x - self.ends, 0.0)


def _register_pytrees() -> None:
    import jax

    jax.tree_util.register_dataclass(Flat, data_fields=[], meta_fields=[])
    jax.tree_util.register_dataclass(Slope, data_fields=["angle_rad"], meta_fields=[])
    jax.tree_util.register_dataclass(Regions, data_fields=[], meta_fields=["regions"])


_register_pytrees()


def terrain_from_config(cfg: TerrainConfig) -> Terrain:
    if cfg.kind == "flat":
        return Flat()
    if cfg.kind == "regions":
        return Regions(tuple(tuple(float(value) for value in region) for region in cfg.regions))
    return Slope(angle_rad=math.radians(cfg.angle_deg))
