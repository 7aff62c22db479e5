"""Terrain: the ground height h(x) and its unit normal n(x), for any array backend.

Both solvers and the verifier only ever call :meth:`Terrain.height` and :meth:`Terrain.normal`, so a new
terrain (steps, gaps) is a new subclass and touches no solver code. Functions must be written with the
backend's operations only (``xp.sin``, ``xp.cos``, arithmetic), so that they evaluate on NumPy/JAX arrays and on
symbolic scalars alike. The friction cone uses ``normal`` as in the seed's section 1.3.4.
"""

from __future__ import annotations

import dataclasses
import math

from cheetah_jax.config import TerrainConfig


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


@dataclasses.dataclass(frozen=True)
class Flat(Terrain):
    def height(self, x, xp):
        return 0.0 * x

    def normal(self, x, xp):
        return 0.0 * x, 0.0 * x + 1.0


@dataclasses.dataclass(frozen=True)
class Slope(Terrain):
    """h(x) = tan(a) x, n = (-sin a, cos a)."""

    angle_rad: float = 0.0

    def height(self, x, xp):
        return math.tan(self.angle_rad) * x

    def normal(self, x, xp):
        return 0.0 * x - math.sin(self.angle_rad), 0.0 * x + math.cos(self.angle_rad)

    @property
    def angle(self) -> float:
        return self.angle_rad


def terrain_from_config(cfg: TerrainConfig) -> Terrain:
    if cfg.kind == "flat":
        return Flat()
    return Slope(angle_rad=math.radians(cfg.angle_deg))
