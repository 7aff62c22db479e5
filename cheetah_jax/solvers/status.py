"""The outcome of a planning solve, with a message that says what it means and what to try."""

from __future__ import annotations

import enum


class PlanStatus(enum.Enum):
    OPTIMAL = "optimal"
    FEASIBLE = "feasible"
    TIME_LIMIT = "time_limit"
    INFEASIBLE = "infeasible"
    NO_SOLUTION = "no_solution"
    FAILED_VERIFICATION = "failed_verification"
    ERROR = "error"

    @property
    def message(self) -> str:
        return _MESSAGES[self]

    @property
    def has_plan(self) -> bool:
        """Whether a solve with this status claims to hold a plan satisfying every constraint."""
        return self in (PlanStatus.OPTIMAL, PlanStatus.FEASIBLE, PlanStatus.TIME_LIMIT)


_MESSAGES = {
    PlanStatus.OPTIMAL: "Proven optimal within the gap limit, and certified by the verifier.",
    PlanStatus.FEASIBLE: "A certified feasible plan; optimality is not proven (local solver or no bound).",
    PlanStatus.TIME_LIMIT: "Stopped at the time limit with a certified incumbent; raise solver.time_limit for a "
                       "smaller gap.",
    PlanStatus.INFEASIBLE: "The solver proved (or strongly indicates) that no plan satisfies the constraints: "
                       "check the task's reach (distance/duration against robot.max_body_speed), the phase "
                       "timing (grid.min_phase_duration x phases <= task.duration <= grid.max_phase_duration x "
                       "phases) and the kinematic boxes (robot.box_size, robot.box_size_front / _hind).",
    PlanStatus.NO_SOLUTION: "No feasible plan was found before the solver stopped: raise solver.time_limit, give a "
                        "start plan, or loosen the task.",
    PlanStatus.FAILED_VERIFICATION: "The solver returned a plan that the independent verifier rejects: the plan "
                                "is not feasible for the exact binary-contact program. Run `cheetah-jax verify` "
                                "on it to see which constraint group fails.",
    PlanStatus.ERROR: "The solver crashed; the error is recorded in the plan's solver section.",
}
