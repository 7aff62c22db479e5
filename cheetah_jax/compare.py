"""Compare plans: cost, constraint violations, contact schedules, timings (``cheetah-jax compare A B``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from cheetah_jax.plan import Plan
from cheetah_jax.program import FEET
from cheetah_jax.verify import verify


def contact_schedule(plan: Plan) -> dict[str, str] | None:
    """Per foot, the contact of each phase (or knot, with per-knot contact) as a 0/1 string, e.g. '1011'."""
    if plan.variables is None:
        return None
    contact = np.asarray(plan.variables.contact)
    return {foot: "".join("1" if c > 0.5 else "0" for c in contact[:, i]) for i, foot in enumerate(FEET)}


def hamming(a: dict[str, str] | None, b: dict[str, str] | None) -> int | None:
    """Entries in which two schedules of the same grid differ (None when either is missing or grids differ)."""
    if a is None or b is None or any(len(a[f]) != len(b[f]) for f in FEET):
        return None
    return sum(x != y for foot in FEET for x, y in zip(a[foot], b[foot]))


def relative_gap(cost: float | None, reference: float | None) -> float | None:
    """(cost - reference) / |reference|: how much worse ``cost`` is than ``reference``."""
    if cost is None or reference is None or reference == 0:
        return None
    return (cost - reference) / abs(reference)


def describe(plan: Plan) -> dict[str, Any]:
    check = verify(plan)
    return {
        "solver": plan.solver.name,
        "status": plan.status,
        "objective": plan.objective,
        "solve_time_s": plan.solver.solve_time_s,
        "gap": plan.solver.gap,
        "dual_bound": plan.solver.dual_bound,
        "verified": check.ok,
        "max_violation": check.max_violation,
        "violations": {name: c.max_violation for name, c in check.groups.items()},
        "contact_schedule": contact_schedule(plan),
    }


def compare_plans(a: Plan, b: Plan) -> dict[str, Any]:
    da, db = describe(a), describe(b)
    return {"a": da, "b": db,
            "relative_cost_gap_b_vs_a": relative_gap(db["objective"], da["objective"]),
            "hamming": hamming(da["contact_schedule"], db["contact_schedule"]),
            "speedup_b_vs_a": (da["solve_time_s"] / db["solve_time_s"]
                               if da["solve_time_s"] and db["solve_time_s"] else None)}


def format_comparison(result: dict[str, Any], names: tuple[str, str]) -> str:
    a, b = result["a"], result["b"]

    def fmt(value, spec=".4g"):
        return "-" if value is None else (format(value, spec) if isinstance(value, float) else str(value))

    rows = [("solver", "solver", "s"), ("status", "status", "s"), ("objective", "objective", ".6g"),
            ("solve time (s)", "solve_time_s", ".3g"), ("gap", "gap", ".3%"), ("dual bound", "dual_bound", ".6g"),
            ("verified", "verified", "s"), ("max violation", "max_violation", ".2e")]
    width = max(len(n) for n in names) + 2
    lines = [f"{'':<16}{names[0]:<{max(width, 24)}}{names[1]}"]
    for label, key, spec in rows:
        lines.append(f"{label:<16}{fmt(a[key], spec):<{max(width, 24)}}{fmt(b[key], spec)}")
    for group in a["violations"]:
        lines.append(f"  {group:<14}{fmt(a['violations'][group], '.2e'):<{max(width, 24)}}"
                     f"{fmt(b['violations'].get(group), '.2e')}")
    for foot in FEET:
        sa = (a["contact_schedule"] or {}).get(foot, "-")
        sb = (b["contact_schedule"] or {}).get(foot, "-")
        lines.append(f"{'contact ' + foot:<16}{sa:<{max(width, 24)}}{sb}")
    lines.append(f"cost of B relative to A: {fmt(result['relative_cost_gap_b_vs_a'], '+.2%')}   "
                 f"contact entries that differ: {fmt(result['hamming'])}   "
                 f"speed-up of B over A: {fmt(result['speedup_b_vs_a'], '.3g')}")
    return "\n".join(lines)
