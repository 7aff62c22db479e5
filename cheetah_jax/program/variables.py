"""Decision variables of the transcription and their flat layout.

With P phases of K knots (N = P K intervals, N + 1 knots):

=============  ===============  ==================================================
field          shape            meaning
=============  ===============  ==================================================
``body``       (N+1, 6)         [x, y, theta, vx, vy, omega] of the CoM, theta nose-up positive
``foot_pos``   (N+1, 2, 2)      [knot, foot (front, hind), (x, y)] in the world frame
``foot_vel``   (N+1, 2, 2)      foot velocities, world frame
``force``      (N+1, 2, 2)      ground reaction forces on the feet, world frame
``contact``    (P, 2) | (N+1, 2)  contact per phase (default) or per knot; 1 = stance
``durations``  (P,)             phase durations; h_k = d_{phase(k)} / K
``region``     contact + (R,)   foothold region bits s, per contact location and foot (1 = stands on region r)
=============  ===============  ==================================================

``region`` has R = 0 columns (no entries) unless the terrain is foothold regions (:mod:`cheetah_jax.program.footholds`),
so every other terrain keeps its variables. ``foot_vel`` has 0 columns (no entries) when the program holds stance
feet by their positions (``[program] stance = "position"``, :mod:`cheetah_jax.program.constraints`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from jaxtyping import Array, Float

from cheetah_jax.program.problem import Problem

BODY_STATES = ("x", "y", "theta", "vx", "vy", "omega")


class Variables(NamedTuple):
    body: Float[Array, "knots 6"]
    foot_pos: Float[Array, "knots 2 2"]
    foot_vel: Float[Array, "knots 2 2"]
    force: Float[Array, "knots 2 2"]
    contact: Float[Array, "contacts 2"]
    durations: Float[Array, " phases"]
    region: Float[Array, "contacts 2 regions"]  # R = 0 columns off foothold regions


def variable_shapes(problem: Problem) -> Variables:
    n = problem.n_knots
    return Variables(body=(n, 6), foot_pos=(n, 2, 2), foot_vel=(n, 2, 2 if problem.stance == "velocity" else 0),
                     force=(n, 2, 2),
                     contact=problem.contact_shape, durations=(problem.n_phases,),
                     region=problem.contact_shape + (problem.n_regions,))


class Layout:
    """Maps :class:`Variables` to one flat vector and back, for any backend."""

    def __init__(self, problem: Problem):
        self.shapes = variable_shapes(problem)
        self.slices: dict[str, slice] = {}
        start = 0
        for name, shape in zip(Variables._fields, self.shapes):
            size = math.prod(shape)
            self.slices[name] = slice(start, start + size)
            start += size
        self.size = start

    def flatten(self, v: Variables, xp) -> object:
        return xp.concatenate([xp.asarray(part).reshape(-1) for part in v])

    def unflatten(self, z) -> Variables:
        return Variables(*(z[self.slices[name]].reshape(shape) for name, shape in zip(Variables._fields, self.shapes)))

    def discrete(self) -> list[bool]:
        """Whether each entry of the flat vector is binary in the exact program: contact and region bits."""
        binary = np.zeros(self.size, bool)
        for name in ("contact", "region"):
            binary[self.slices[name]] = True
        return binary.tolist()

    def names(self) -> list[str]:
        """A readable name for every entry of the flat vector, e.g. ``force[3,front,y]``."""
        labels = {"body": [BODY_STATES], "foot_pos": [("front", "hind"), ("x", "y")],
                  "foot_vel": [("front", "hind"), ("x", "y")], "force": [("front", "hind"), ("x", "y")],
                  "contact": [("front", "hind")], "durations": [],
                  "region": [("front", "hind"), tuple(f"r{r}" for r in range(self.shapes.region[-1]))]}
        out = []
        for name, shape in zip(Variables._fields, self.shapes):
            for index in np.ndindex(*shape):
                parts = [str(index[0])] + [labels[name][i][j] for i, j in enumerate(index[1:])]
                out.append(f"{name}[{','.join(parts)}]")
        return out


def contact_per_knot(problem: Problem, contact):
    """Contact of every knot, (N+1, 2): knot k takes the contact of phase min(k // K, P - 1)."""
    return contact[problem.phase_of_knot] if problem.contact_per == "phase" else contact


def interval_steps(problem: Problem, durations):
    """Step h_k of every interval, (N,)."""
    return durations[problem.phase_of_interval] / problem.knots_per_phase
