"""The independent verifier: a float64 NumPy check of every constraint group against binary contacts.

:func:`verify_variables` checks variables against a :class:`~cheetah_jax.program.Problem`: every group of
``CONSTRAINT_GROUPS`` is evaluated, a group's violation is |r| for equalities and max(r, 0) for inequalities, the
largest one is reported with where it happens (knot, foot), and contacts must be 0 or 1 (a relaxed value fails
``contact``), foothold region bits too (``foothold_choice``). A stance foot off every region (in a gap) fails
``foothold``. Every solver certifies its candidates with it, at the tolerance the run was given.

:func:`verify` reads nothing but a plan (file): the resolved config in it rebuilds the problem, the stored
trajectory gets :func:`verify_variables`, and what a solver could get wrong in the file itself is checked too: the
per-knot contacts must match the phases they expand, and the knot times must match the phase durations
(``timing``). Solver status strings play no part.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from cheetah_jax.plan import Plan, knot_times
from cheetah_jax.program import CONSTRAINT_GROUPS, FEET, NUMPY, Kind, Problem, Variables, contact_per_knot

DEFAULT_TOL = 1e-5


@dataclasses.dataclass(frozen=True)
class GroupCheck:
    max_violation: float
    knot: int | None
    foot: str | None

    def to_dict(self) -> dict[str, Any]:
        return {"max_violation": self.max_violation, "knot": self.knot, "foot": self.foot}


@dataclasses.dataclass(frozen=True)
class Verification:
    ok: bool
    tol: float
    groups: dict[str, GroupCheck]
    reason: str = ""

    @property
    def failed_groups(self) -> list[str]:
        return [name for name, check in self.groups.items() if not check.max_violation <= self.tol]

    @property
    def max_violation(self) -> float:
        return max((c.max_violation for c in self.groups.values()), default=float("inf"))

    def to_dict(self) -> dict[str, Any]:
        return {name: check.to_dict() for name, check in self.groups.items()}

    def summary(self) -> str:
        if self.reason:
            return self.reason
        if self.ok:
            return f"verified: every group within {self.tol:g} (max violation {self.max_violation:.2e})"
        return f"FAILED: {', '.join(self.failed_groups)} exceed {self.tol:g}"


def _worst(violation: np.ndarray, per: str, problem: Problem) -> GroupCheck:
    if violation.size == 0:
        return GroupCheck(0.0, None, None)
    flat = int(np.argmax(np.where(np.isnan(violation), np.inf, violation)))
    location, foot, _ = np.unravel_index(flat, violation.shape)
    value = float(violation.reshape(-1)[flat])
    if per == "contact":
        per = problem.contact_per
    knots = problem.knots_per_phase
    knot = {"knot": int(location), "phase": int(location) * knots, "middle": int(location) * knots + knots // 2,
            "task": None}[per]
    return GroupCheck(value if np.isfinite(value) else float("inf"), knot,
                      FEET[foot] if violation.shape[1] == 2 else None)


def _merge(a: GroupCheck, b: GroupCheck) -> GroupCheck:
    return a if a.max_violation >= b.max_violation else b


def verify_variables(problem: Problem, variables: Variables, tol: float = DEFAULT_TOL) -> Verification:
    """Check ``variables`` against ``problem``: every constraint group, and contacts exactly 0 or 1.

    This is the certificate every solver applies to its candidates (it needs no plan file); :func:`verify` adds
    the checks of what a file stores beside the variables.
    """
    v = Variables(*(np.asarray(part, dtype=np.float64) for part in variables))
    groups: dict[str, GroupCheck] = {}
    for group in CONSTRAINT_GROUPS:
        residual = np.asarray(group.residual(problem, v, NUMPY), dtype=np.float64)
        violation = np.abs(residual) if group.kind is Kind.EQUALITY else np.maximum(residual, 0.0)
        groups[group.name] = _worst(violation, group.per, problem)
    for name, bits in (("contact", v.contact[..., None]), ("foothold_choice", v.region)):
        not_binary = np.minimum(np.abs(bits), np.abs(1.0 - bits))
        groups[name] = _merge(groups[name], _worst(not_binary, "contact", problem))
    return _verdict(groups, tol)


def verify(plan: Plan, tol: float = DEFAULT_TOL) -> Verification:
    """Check a plan (file): :func:`verify_variables` on the problem its config rebuilds, and the stored per-knot
    contacts and knot times against what its variables imply."""
    if plan.variables is None:
        return Verification(False, tol, {}, reason="FAILED: the plan holds no trajectory (the solver found none)")
    problem = plan.problem()
    v = Variables(*(np.asarray(part, dtype=np.float64) for part in plan.variables))
    groups = dict(verify_variables(problem, v, tol).groups)
    if plan.stored_knot_contact is not None:
        mismatch = np.abs(plan.stored_knot_contact - contact_per_knot(problem, v.contact))[:, :, None]
        groups["contact"] = _merge(groups["contact"], _worst(mismatch, "knot", problem))
    if plan.stored_times is not None:
        times = knot_times(problem, v.durations)
        if plan.stored_times.shape != times.shape:
            groups["timing"] = GroupCheck(float("inf"), None, None)
        else:
            drift = np.abs(plan.stored_times - times)[:, None, None]
            groups["timing"] = _merge(groups["timing"], _worst(drift, "knot", problem))
    return _verdict(groups, tol)


def _verdict(groups: dict[str, GroupCheck], tol: float) -> Verification:
    return Verification(all(check.max_violation <= tol for check in groups.values()), tol, groups)


def format_report(result: Verification) -> str:
    lines = [f"{'group':<15} {'max violation':>14}  {'knot':>5}  foot"]
    for name, check in result.groups.items():
        flag = "" if check.max_violation <= result.tol else "   <-- exceeds tolerance"
        knot = "-" if check.knot is None else str(check.knot)
        lines.append(f"{name:<15} {check.max_violation:>14.3e}  {knot:>5}  {check.foot or '-'}{flag}")
    lines.append(result.summary())
    return "\n".join(lines)
