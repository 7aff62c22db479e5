"""Formulation tightenings for the exact solvers: valid for every optimal plan, each one switchable.

* ``tighten_bounds``: the per-knot bounds of :func:`cheetah_jax.program.bounds.tighten_bounds` instead of the
  uniform physical ones.
* ``tight_big_m``: the foot-height big-M row ``P_y - h(P_x) <= M (1 - c)`` once more with the knot's own
  ``M_k = max P_y,k - min h`` from the (tightened) bounds, which is smaller than the program's uniform M, so the
  relaxation at fractional c is tighter. The program's rows stay as they are (the verifier checks those).
* ``foothold_hull`` (foothold regions): the convex hull of where a foot may be, per knot and foot. A foot is in
  swing (c = 0, every s_r = 0, anywhere in the feet's x range [x_lo, x_hi], at most y_hi high) or stands on one
  region r (s_r = 1: inside [a_r, b_r] at height h_r); the hull of that disjunction, projected onto (P, c, s), is

      sum_r a'_r s_r + x_lo (1 - c) <= P_x <= sum_r b'_r s_r + x_hi (1 - c),
      sum_r h_r s_r + y_lo (1 - c) <= P_y <= sum_r h_r s_r + y_hi (1 - c),

  with [a'_r, b'_r] region r's interval clipped to [x_lo, x_hi] (the hull of intervals in one coordinate is their
  ends weighted by the bits), the knot's own bounds. With three or more regions the program's ``foothold`` big-M
  rows leave a foot split between two stones free to stand beyond both; and the stance height is linear in the
  bits where the program's rows reach it through the piecewise-linear h(x) of the gaps.
* ``final_knot_dominance`` (Euler, non-periodic tasks): the final knot's forces and foot velocities enter no
  dynamics row (Euler uses rates at k < N) and carry zero cost weight, so fixing them to 0 (and, with per-knot
  contacts, the final contact bits to 0) keeps an optimal plan: a dominance reduction, not a relaxation.
* ``objective_bound``: a lower bound on the cost from the vertical impulse. Every task has vy(T) = vy(0), so the
  dynamics give ``sum_k eta_k G_k = T`` with ``G_k = sum_i F_y,k^i / (m g)`` and ``eta_k`` the scheme's weight of
  knot k in the step sums (Euler: ``eta_k = h_k``). By Cauchy-Schwarz over feet and knots the force cost
  ``c0 sum_k w_k sum_i |F_k^i|^2 / (m g)^2 >= (c0 / 2) T^2 / sum_k eta_k^2 / w_k``, and the denominator is a convex
  quadratic in the durations, largest at a vertex of ``{d_lo <= d <= d_hi, sum d = T}``. With ``"report"`` the
  constant joins SCIP's dual bound (the larger of the two is reported, and stops the search at the gap limit);
  with ``"impose"`` it is also the epigraph variable's lower bound, which flattens the LP objective at every
  node below it (measured: SCIP then branches with less information and finds plans later).

No symmetry breaking is added: front and hind feet differ, and phases with equal contacts are not
interchangeable (each phase has its own knots and duration), so the program has no exact symmetry to break;
the one exact redundancy, the final knot, is the dominance above.
"""

from __future__ import annotations

import itertools

import numpy as np

from cheetah_jax import program
from cheetah_jax.program import bounds
from cheetah_jax.program.cost import quadrature_weights

#: Every tightening off, and the steps that switch them on one after another (the benchmark's variants, on flat
#: tasks: ``foothold_hull`` adds nothing there, and configs/compare_footholds_scip_rounding.toml measures it).
UNTIGHTENED = {"tighten_bounds": False, "tight_big_m": False, "foothold_hull": False, "final_knot_dominance": False,
               "objective_bound": "off"}
LADDER = (("tighten_bounds", True), ("tight_big_m", True), ("final_knot_dominance", True),
          ("objective_bound", "report"), ("objective_bound", "impose"))


def describe(options) -> dict[str, bool | str]:
    return {name: getattr(options, name) for name in UNTIGHTENED}


def solver_bounds(problem: program.Problem, options) -> tuple[program.Variables, program.Variables]:
    lower, upper = bounds.physical_bounds(problem)
    if options.tighten_bounds:
        lower, upper = bounds.tighten_bounds(problem, lower, upper)
    if options.final_knot_dominance and final_knot_is_free(problem):
        for part in ("force", "foot_vel"):
            getattr(lower, part)[-1] = 0.0
            getattr(upper, part)[-1] = 0.0
        if problem.contact_per == "knot":
            lower.contact[-1] = upper.contact[-1] = 0.0
    return lower, upper


def final_knot_is_free(problem: program.Problem) -> bool:
    """Euler uses rates only at k < N and weighs knot N by 0; periodic tasks tie knot N to knot 0."""
    return problem.scheme == "euler" and problem.task_kind != "periodic"


def extra_rows(problem: program.Problem, v: program.Variables, lower: program.Variables,
               upper: program.Variables, options, xp) -> dict[str, np.ndarray]:
    """Additional valid ``<= 0`` rows (scaled to O(1)), by name."""
    rows = {}
    if options.tight_big_m:
        rows.update(tight_big_m_rows(problem, v, lower, upper, xp))
    if options.foothold_hull and problem.n_regions:
        rows.update(foothold_hull_rows(problem, v, lower, upper))
    return rows


def tight_big_m_rows(problem: program.Problem, v: program.Variables, lower: program.Variables,
                     upper: program.Variables, xp) -> dict[str, np.ndarray]:
    """The ``tight_big_m`` rows of the module docstring, at the knots where the knot's M is below the program's."""
    px, py = v.foot_pos[..., 0], v.foot_pos[..., 1]
    ground, _ = problem.terrain.height_range(lower.foot_pos[..., 0], upper.foot_pos[..., 0])
    big_m = upper.foot_pos[..., 1] - ground  # (knots, feet)
    useful = big_m < 0.99 * float(problem.big_m_height)
    if not useful.any():
        return {}
    swing = 1.0 - program.contact_per_knot(problem, v.contact)
    rows = (py - problem.terrain.height(px, xp)) / np.maximum(big_m, 1e-9) - swing
    return {"tight_big_m_height": rows[useful]}


def foothold_hull_rows(problem: program.Problem, v: program.Variables, lower: program.Variables,
                       upper: program.Variables) -> dict[str, np.ndarray]:
    """The ``foothold_hull`` rows (knots, feet) of the module docstring, x rows over the x range's width and y rows
    over the y range's height, with each knot's own bounds as [x_lo, x_hi] and [y_lo, y_hi]."""
    terrain = problem.terrain
    s = program.contact_per_knot(problem, v.region)  # (knots, feet, R)
    swing = 1.0 - program.contact_per_knot(problem, v.contact)
    px, py = v.foot_pos[..., 0], v.foot_pos[..., 1]
    (x_lo, y_lo), (x_hi, y_hi) = np.moveaxis(lower.foot_pos, -1, 0), np.moveaxis(upper.foot_pos, -1, 0)
    width = np.maximum(x_hi - x_lo, 1e-9)
    height = np.maximum(y_hi - y_lo, 1e-9)
    # each region's interval within the knot's x range: the ends a foot standing on it can reach
    start, end = ((s * np.clip(np.asarray(ends, float), x_lo[..., None], x_hi[..., None])).sum(axis=-1)
                  for ends in (terrain.starts, terrain.ends))
    level = (s * np.asarray(terrain.heights, float)).sum(axis=-1)
    return {"foothold_hull_x_low": (start + x_lo * swing - px) / width,
            "foothold_hull_x_high": (px - end - x_hi * swing) / width,
            "foothold_hull_y_low": (level + y_lo * swing - py) / height,
            "foothold_hull_y_high": (py - level - y_hi * swing) / height}


def objective_lower_bound(problem: program.Problem, options) -> float:
    """The impulse bound on the cost (0 when the switch is off)."""
    if options.objective_bound == "off" or problem.w_force == 0:
        return 0.0
    lower, upper = solver_bounds(problem, options)
    d_lo, d_hi = lower.durations, upper.durations
    weights = quadrature_weights(problem)
    worst = max(_impulse_denominator(problem, d, weights) for d in duration_vertices(d_lo, d_hi, problem.duration))
    return float(problem.w_force * problem.nominal_step * problem.duration ** 2 / (2 * worst))


def duration_vertices(d_lo: np.ndarray, d_hi: np.ndarray, total: float):
    """Vertices of {d_lo <= d <= d_hi, sum d = total}: every coordinate but one at a bound."""
    n = d_lo.size
    for free in range(n):
        others = [p for p in range(n) if p != free]
        for choice in itertools.product((0, 1), repeat=n - 1):
            d = np.empty(n)
            d[others] = np.where(choice, d_hi[others], d_lo[others])
            d[free] = total - d[others].sum()
            if d_lo[free] - 1e-12 <= d[free] <= d_hi[free] + 1e-12:
                yield d


def _impulse_denominator(problem: program.Problem, durations: np.ndarray, weights: np.ndarray) -> float:
    """sum_k eta_k^2 / w_k for the scheme's impulse weights eta (the force at knot k enters with eta_k)."""
    h = program.interval_steps(problem, durations)
    eta = np.zeros(problem.n_knots)
    if problem.scheme == "euler":
        eta[:-1] = h
    else:
        eta[:-1] += h / 2
        eta[1:] += h / 2
    if np.any((weights == 0) & (eta > 0)):
        return np.inf  # a knot pushes without cost: no bound
    mask = weights > 0
    return float((eta[mask] ** 2 / weights[mask]).sum())
