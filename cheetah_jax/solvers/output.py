"""What a solver returns (:class:`SolverOutput`) and what a plan file records about its solve (:class:`SolverReport`).

Every field a reader compares across solvers is typed: the guarantee, the proven dual bound and gap, the bound
history (:class:`BoundSample`), how a start plan was used (:class:`StartUse`), the compile time, the verifier's
verdict (:class:`VerificationSummary`). What only one solver has (SCIP's node count, the enumeration's table of
sequences, the relaxed planner's per-start rows) is in ``details``, a JSON-ready dict of that solver's extras.

In a plan file the report is the ``solver`` object: the typed fields under their own keys and the details merged
beside them, as plan files have always been written, so :meth:`SolverReport.from_dict` reads every earlier file.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from cheetah_jax.solvers.status import PlanStatus


def _without_none(pairs: dict[str, Any]) -> dict[str, Any]:
    return {key: value for key, value in pairs.items() if value is not None}


@dataclasses.dataclass(frozen=True)
class BoundSample:
    """The primal and dual bounds at one moment of a branch-and-bound search (None where there is none yet).

    ``dual`` is the bound reported (SCIP's dual bound, raised by a valid bound SCIP does not know);
    ``scip_dual`` is SCIP's own; ``event`` says why the sample was taken ("start", "incumbent", "sample", "final").
    """

    time_s: float
    primal: float | None
    dual: float | None
    scip_dual: float | None = None
    event: str = "sample"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BoundSample:
        return cls(data["time_s"], data.get("primal"), data.get("dual"), data.get("scip_dual"),
                   data.get("event", "sample"))


@dataclasses.dataclass(frozen=True)
class StartUse:
    """Whether a start plan was given and what the solver made of it.

    ``accepted``: the start entered the solve as it is (SCIP: as a feasible incumbent; Bonmin, the relaxed
    planners: as an initial point); ``mode`` says how, ``reason`` why it was not, and ``objective`` is its cost
    where the solver evaluated it. None marks what does not apply.
    """

    given: bool
    accepted: bool | None = None
    mode: str | None = None
    reason: str | None = None
    objective: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return _without_none(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StartUse:
        # Bonmin's reports before the typed results said {"given", "used_as"}: the start was the root's initial point
        if "used_as" in data:
            return cls(data["given"], accepted=data["given"] or None, mode=data["used_as"] if data["given"] else None)
        return cls(data["given"], data.get("accepted"), data.get("mode"), data.get("reason"), data.get("objective"))


def ignored_start(given: bool, reason: str) -> StartUse:
    """The start use of a solver that always starts from its own deterministic guesses."""
    return StartUse(given, accepted=False, reason=reason) if given else StartUse(False)


@dataclasses.dataclass(frozen=True)
class SolverOutput:
    """One solve, as the solver reports it (before :func:`~cheetah_jax.solvers.run.run_solver` certifies it).

    ``variables`` and ``objective`` are the plan (None when the solver has none); ``status`` is the solver's claim;
    ``dual_bound`` and ``gap`` are set only by a solver that proves them; ``message`` explains a missing plan or an
    infeasibility verdict; ``error`` (with ``traceback``) a crash.
    """

    variables: Any  # cheetah_jax.program.Variables | None
    status: PlanStatus
    objective: float | None
    _: dataclasses.KW_ONLY
    start: StartUse
    guarantee: str = ""
    dual_bound: float | None = None
    gap: float | None = None
    history: tuple[BoundSample, ...] = ()
    compile_time_s: float | None = None
    message: str | None = None
    error: str | None = None
    traceback: str | None = None
    details: dict[str, Any] = dataclasses.field(default_factory=dict)

    @classmethod
    def crash(cls, exc: BaseException, start_given: bool) -> SolverOutput:
        """A solver that raised: a result to report (with the traceback), not a reason to lose the run."""
        import traceback

        start = StartUse(start_given, accepted=False, reason="the solver crashed")
        return cls(None, PlanStatus.ERROR, None, start=start, error=f"{type(exc).__name__}: {exc}",
                   traceback="".join(traceback.format_exception(type(exc), exc, exc.__traceback__)))


@dataclasses.dataclass(frozen=True)
class VerificationSummary:
    """The verifier's verdict on a plan, as its file records it (:class:`cheetah_jax.verify.Verification` in full)."""

    ok: bool
    tol: float
    max_violation: float
    failed_groups: tuple[str, ...]

    @classmethod
    def of(cls, check) -> VerificationSummary:
        """From a :class:`~cheetah_jax.verify.Verification`."""
        return cls(check.ok, check.tol, check.max_violation, tuple(check.failed_groups))

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "tol": self.tol, "max_violation": self.max_violation,
                "failed_groups": list(self.failed_groups)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> VerificationSummary:
        return cls(data["ok"], data["tol"], data["max_violation"], tuple(data["failed_groups"]))


#: Keys of the typed fields in a plan file's ``solver`` object; every other key is a solver's detail.
_TYPED_KEYS = frozenset({"name", "solve_time_s", "compile_time_s", "gap", "dual_bound", "guarantee", "history",
                         "start", "message", "failure", "error", "traceback", "verification", "claimed_status"})


@dataclasses.dataclass
class SolverReport:
    """A plan file's ``solver`` section: which solver ran, for how long, what it proved, what the verifier said.

    ``solve_time_s`` is the solver's wall time (compilation included; ``compile_time_s`` is its share where the
    solver compiles); ``claimed_status`` is set when the verifier rejected a plan the solver claimed, and holds
    that claim (the plan's status is then ``failed_verification``).
    """

    name: str
    solve_time_s: float | None = None
    guarantee: str = ""
    compile_time_s: float | None = None
    gap: float | None = None
    dual_bound: float | None = None
    history: tuple[BoundSample, ...] = ()
    start: StartUse | None = None
    message: str | None = None
    error: str | None = None
    traceback: str | None = None
    verification: VerificationSummary | None = None
    claimed_status: str | None = None
    details: dict[str, Any] = dataclasses.field(default_factory=dict)

    @classmethod
    def of(cls, name: str, solve_time_s: float, out: SolverOutput) -> SolverReport:
        """The report of ``out`` (not yet verified)."""
        return cls(name=name, solve_time_s=solve_time_s, guarantee=out.guarantee, compile_time_s=out.compile_time_s,
                   gap=out.gap, dual_bound=out.dual_bound, history=out.history, start=out.start,
                   message=out.message, error=out.error, traceback=out.traceback, details=dict(out.details))

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of a plan file: ``gap`` and ``dual_bound`` always, other fields where they are set."""
        out: dict[str, Any] = {"name": self.name, "solve_time_s": self.solve_time_s, "gap": self.gap,
                               "dual_bound": self.dual_bound}
        out |= _without_none({
            "guarantee": self.guarantee or None,
            "compile_time_s": self.compile_time_s,
            "history": [sample.to_dict() for sample in self.history] or None,
            "start": None if self.start is None else self.start.to_dict(),
            "message": self.message, "error": self.error, "traceback": self.traceback,
        })
        out |= self.details
        out |= _without_none({"verification": None if self.verification is None else self.verification.to_dict(),
                              "claimed_status": self.claimed_status})
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SolverReport:
        """Read a plan file's ``solver`` object (``failure``, the older key of a missing plan's reason, included)."""
        verification, start = data.get("verification"), data.get("start")
        return cls(
            name=data.get("name", "?"), solve_time_s=data.get("solve_time_s"), guarantee=data.get("guarantee", ""),
            compile_time_s=data.get("compile_time_s"), gap=data.get("gap"), dual_bound=data.get("dual_bound"),
            history=tuple(BoundSample.from_dict(row) for row in data.get("history") or ()),
            start=None if start is None else StartUse.from_dict(start),
            message=data.get("message", data.get("failure")), error=data.get("error"),
            traceback=data.get("traceback"),
            verification=None if verification is None else VerificationSummary.from_dict(verification),
            claimed_status=data.get("claimed_status"),
            details={key: value for key, value in data.items() if key not in _TYPED_KEYS})
