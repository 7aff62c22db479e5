"""Per-solver options, the ``[solver.<name>]`` tables of a plan config.

Each solver keeps its own class here (beside the config it belongs to, below the solvers that read it); every
field has a default and a comment.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from cheetah_jax.config.loading import ConfigError
from cheetah_jax.config.schedule import parse_sequence


@dataclasses.dataclass(frozen=True)
class ScipOptions:
    """SCIP (:mod:`cheetah_jax.solvers.scip`); time, gap, node limits and seed come from ``[solver]``."""

    history_interval: float = 1.0  # s between dual-bound samples in the incumbent history (new incumbents always)
    tighten_bounds: bool = True  # physics-tightened variable bounds (cheetah_jax.program.bounds.tighten_bounds)
    tight_big_m: bool = True  # extra big-M rows with M from the tightened bounds (cheetah_jax.solvers.tightening)
    foothold_hull: bool = True  # foothold regions: the convex hull of a foot's positions as extra linear rows
    nlp_rounding: bool = True  # after each node's LP, solve its rounded contact schedule with Ipopt and hand a
    # certified plan to SCIP (cheetah_jax.solvers.scip_rounding): SCIP's own heuristics find none on footholds
    rounding_stones: int = 2  # stone choices the rounding heuristic solves per schedule at most
    rounding_iterations: int = 500  # Ipopt iterations per rounding solve
    obbt: bool = True  # SCIP's LP-based bound tightening at the root (propagating/obbt): on the foothold tasks it
    # spends 53 of 60 s there and SCIP never branches; false switches it off
    root_cut_rounds: int = -1  # separation rounds at the root (separating/maxroundsroot), -1 = SCIP's no limit
    objective_bound: Literal["off", "report", "impose"] = "report"  # impulse bound on the cost: joins the dual
    # bound ("report"), or is also the epigraph's lower bound in SCIP's LP ("impose"; flattens the LP objective)
    final_knot_dominance: bool = True  # Euler, non-periodic: fix the final knot's unused forces and foot velocities
    partial_start: bool = True  # offer a rejected start's contact bits as a partial solution
    feasibility_tol: float = 1e-7  # SCIP numerics/feastol (the verifier checks 1e-5 on scaled rows)
    emphasis: Literal["default", "feasibility", "aggressive_heuristics"] = "default"  # SCIP's search emphasis:
    # "feasibility" (SCIP's emphasis setting: find any incumbent first), or its primal heuristics set to aggressive
    verbose: bool = False  # print SCIP's log

    def validate(self) -> None:
        if self.history_interval <= 0 or not 0 < self.feasibility_tol < 1e-4:
            raise ConfigError("solver.scip.history_interval must be > 0 and solver.scip.feasibility_tol in (0, 1e-4)")
        if self.rounding_stones < 1 or self.rounding_iterations < 1 or self.root_cut_rounds < -1:
            raise ConfigError("solver.scip.rounding_stones and rounding_iterations must be >= 1 and "
                              "solver.scip.root_cut_rounds >= -1 (-1 = no limit)")


@dataclasses.dataclass(frozen=True)
class BonminOptions:
    """Bonmin through CasADi (:mod:`cheetah_jax.solvers.bonmin`): NLP branch-and-bound, local on the continuous part."""

    algorithm: Literal["B-BB", "B-OA", "B-QG", "B-Hyb", "B-Ecp", "B-iFP"] = "B-BB"  # B-BB: NLP branch-and-bound
    resolves_at_root: int = 3  # extra Ipopt solves of the root from perturbed starts (nonconvexity heuristic): on
    # the stairs Ipopt calls the root infeasible from the initial guess and solves it from a perturbed one
    resolves_at_node: int = 0  # the same at every node
    node_iterations: int = 500  # Ipopt iterations per node NLP; a node cut by it is fathomed (as the enumeration
    # stops a sequence at solver.enumerate.max_iter): at Ipopt's 3,000 one infeasible node ran past a 120 s limit
    variable_selection: Literal["osi-simple", "strong-branching", "reliability-branching"] = "osi-simple"
    # osi-simple: the most fractional bit, one NLP per node (Bonmin's "most-fractional" crashed in Cbc's
    # CbcNode::chooseBranch on the step task, 3 runs of 3); strong branching solves up to 2 x 20 more per node
    verbose: bool = False  # print Bonmin's and Ipopt's logs

    def validate(self) -> None:
        if self.resolves_at_root < 0 or self.resolves_at_node < 0 or self.node_iterations < 1:
            raise ConfigError("solver.bonmin.resolves_at_root and resolves_at_node must be >= 0, node_iterations >= 1")


@dataclasses.dataclass(frozen=True)
class EnumerateOptions:
    """Enumeration of every contact sequence (:mod:`cheetah_jax.solvers.enumerate`), one Ipopt NLP each."""

    backend: Literal["ipopt", "jax"] = "ipopt"  # Ipopt per sequence in worker processes, or our JAX interior point
    workers: int = 0  # Ipopt worker processes, or JAX batches solved at once on threads; 0 = one per core
    batch: int = 64  # JAX: at most this many sequences per compiled batch, fewer so that every thread gets one (the
    # time limit is checked between batches)
    max_sequences: int = 4096  # refuse (with a clear message) above this many sequences, i.e. 4^6
    max_iter: int = 3000  # Ipopt (or interior-point) iterations per sequence
    max_seconds: float = 20.0  # Ipopt wall time per sequence (infeasible sequences can take long to be declared so)

    def validate(self) -> None:
        if self.workers < 0 or self.max_sequences < 1 or self.max_iter < 1 or self.max_seconds <= 0 \
                or self.batch < 1:
            raise ConfigError("solver.enumerate.workers must be >= 0, max_sequences, max_iter and batch >= 1, "
                              "max_seconds > 0")


@dataclasses.dataclass(frozen=True)
class RelaxedOptions:
    """The relaxed planner (:mod:`cheetah_jax.relaxed`); the schedule fields also drive the Ipopt peer."""

    inner: Literal["newton", "lbfgs", "adam"] = "newton"  # newton: interior-point stages (second order); lbfgs,
    # adam: augmented-Lagrangian stages and polish (first order)
    continuation: Literal["penalty", "scholtes"] = "penalty"  # newton: the penalty on c (1 - c) alone, or with
    # Scholtes rows (contact x gap, (1 - contact) x force, contact x foot speed^2 <= tau, tau shrinking)
    starts: int = 4  # multi-start initial guesses (at most: see start_group); the best certified plan wins. 4, not 8:
    # the schedule search's restarts cover other basins; with 4 (and with 2) starts every one of the quality
    # benchmark's seeded tasks stays within 1 % of the enumeration's best (results/relaxed/README.md)
    start_group: int = 2  # newton: the starts run in groups of this many, the next group only while every start so
    # far has found a rounding no earlier start had (cheetah_jax.relaxed.second_order.newton_homotopy); 0 = every
    # start. Start i is the same whatever `starts` is, so a run that stops after k starts plans as starts = k
    vmap_width: int = 0  # 0: vmap the whole batch; w > 0: lax.map over chunks of w vmapped solves
    start_noise: float = 0.1  # size of the seeded perturbation of each extra start (fraction of each bound range)
    penalty_start: float = 0.1  # homotopy weight on sum c (1 - c) at the first stage
    penalty_end: float = 100.0  # weight at the last stage (geometric schedule in between)
    penalty_stages: int = 5  # number of homotopy stages
    complementarity: float = 0.0  # extra weight on force x foot height and force x foot speed products
    outer_per_stage: int = 6  # augmented-Lagrangian outer iterations per homotopy stage
    inner_iters: int = 500  # inner iterations per outer iteration
    polish_outer: int = 10  # outer iterations of the fixed-contact augmented-Lagrangian polish
    polish_inner_iters: int = 200  # inner iterations per polish outer iteration
    tolerance: float = 1e-7  # polish constraint tolerance (scaled residuals; the verifier checks 1e-5)
    sqp_steps: int = 100  # SQP steps on the active rows after the polish (0 = none)
    sqp_regularization: float = 1.0  # added to the cost's diagonal Hessian in the SQP metric (scaled units)
    newton_steps: int = 4  # Gauss-Newton feasibility-projection steps at the end (0 = none)
    lbfgs_memory: int = 10  # stored pairs of L-BFGS
    adam_learning_rate: float = 0.01  # step size of Adam
    tau_start: float = 0.1  # scholtes: bound on the contact products at the first stage
    tau_end: float = 1e-4  # ... at the last stage (geometric in between)
    stage_iterations: int = 100  # newton: interior-point iterations per homotopy stage
    stage_tolerance: float = 1e-6  # newton: optimality and constraint tolerance of the last homotopy stage
    early_stage_tolerance: float = 1e-3  # newton: ... of every earlier stage (its point only starts the next).
    # 1e-3, not 1e-6: the 60 seeded quality tasks stay certified and within 1 % of the enumeration's best, the search
    # unchanged, every task's schedule and cost the same as at 1e-6, in 33 % fewer homotopy iterations
    # (results/relaxed/20261218T025356Z against 20261218T023130Z)
    warm_mu: float = 0.01  # newton: barrier parameter a warm-started stage restarts from (at least)
    search_flips: int = 2  # schedule search: bit flips of the rounded contacts in the first batch (0: the roundings
    # only); 2 also tries two-flip moves once the best schedule's one-flip neighbours are all solved
    search_width: int = 16  # schedule search: fixed-contact NLPs per batch (cheapest predicted first)
    search_iterations: int = 150  # schedule search: interior-point iterations per fixed-contact NLP
    search_stall_window: int = 10  # schedule search: > 0 stops a fixed-contact NLP whose least constraint violation
    # so far has not halved over this many iterations (above 1e-3), as locally infeasible; 0 = off. Measured
    # (results/relaxed/20261217T195434Z): configs/translate.toml's 256 schedules, the same 23 certified at the same
    # costs in 41 % of the iterations; a 4 x 6 task's 256, 97 of 98 (HDFD, which plateaus at 9e-3 for 40
    # iterations, then converges) in 70 %, the best unchanged. The incumbent's neighbours it stopped are solved
    # again with it off before the search ends (translate: 79 -> 86 solves, same plan)
    search_rounds: int = 1  # schedule search: batches of two-flip moves at most (one-flip neighbours of the best
    # schedule are always all solved before the search stops). 1, not 3: with the restarts the 60 seeded quality
    # tasks stay within 1 % of the enumeration's best with 17 % fewer solves (results/relaxed/20261218T001158Z)
    search_restarts: int = 4  # schedule search: descents from other basins once the local search stops (structured
    # gaits, then the homotopy's roundings; 0 = none; see cheetah_jax.relaxed.second_order.schedule_search)
    search_warm_start: bool = False  # schedule search: start each move's fixed-contact NLP from its centre's plan
    # (pushed inside the move's bounds) instead of the schedule's initial guess
    search_stones: int = 1  # schedule search on foothold terrain: stone choices solved per contact schedule until
    # one certifies, the relaxation's region bits first, then the nearest (program.nearest_stones.stone_choices)
    threads: int = 0  # newton: homotopy starts and the search's fixed-contact NLPs solved at once, one per thread
    # (cheetah_jax.threads); 0 = one per core. The plans do not depend on it

    def validate(self) -> None:
        for name in ("starts", "penalty_stages", "outer_per_stage", "inner_iters", "polish_outer",
                     "polish_inner_iters", "lbfgs_memory", "stage_iterations", "search_width", "search_iterations",
                     "search_rounds", "search_stones"):
            if getattr(self, name) < 1:
                raise ConfigError(f"solver.relaxed.{name} = {getattr(self, name)} must be >= 1")
        for name in ("penalty_start", "penalty_end", "tolerance", "adam_learning_rate", "sqp_regularization",
                     "tau_start", "tau_end", "stage_tolerance", "early_stage_tolerance", "warm_mu"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"solver.relaxed.{name} = {getattr(self, name)} must be > 0")
        if self.penalty_end < self.penalty_start:
            raise ConfigError("solver.relaxed.penalty_end must be >= solver.relaxed.penalty_start (the weight rises)")
        if self.tau_end > self.tau_start:
            raise ConfigError("solver.relaxed.tau_end must be <= solver.relaxed.tau_start (the bound shrinks)")
        for name in ("start_noise", "complementarity", "sqp_steps", "newton_steps", "vmap_width", "search_flips",
                     "search_stall_window", "search_restarts", "threads", "start_group"):
            if getattr(self, name) < 0:
                raise ConfigError(f"solver.relaxed.{name} = {getattr(self, name)} must be >= 0")


@dataclasses.dataclass(frozen=True)
class IpoptOptions:
    """Ipopt for the Ipopt peer (the relaxed program with the homotopy of ``[solver.relaxed]``) and fixed_schedule."""

    tol: float = 1e-8  # Ipopt's optimality tolerance
    max_iter: int = 3000  # Ipopt iterations per homotopy stage or polish
    linear_solver: str = "mumps"  # Ipopt's linear solver (mumps ships with CasADi)
    stall_window: int = 20  # the peer's schedule search: > 0 stops a fixed-contact solve as locally infeasible
    # when, every this many iterations, its least constraint violation so far is above 1e-3 and above stall_decrease
    # x its value a window earlier (cheetah_jax.solvers.ipopt_schedules.StallStop); 0 = off. Not the JAX search's
    # 10 and 0.5: Ipopt's feasible foothold solves creep (the step's D..D 0.28 -> 0.26 from iteration 20 to 30,
    # certified at 134), its infeasible ones sit at 1.1 from iteration 10 to 60
    stall_decrease: float = 0.9

    def validate(self) -> None:
        if self.tol <= 0 or self.max_iter < 1 or self.stall_window < 0 or not 0 < self.stall_decrease < 1:
            raise ConfigError("solver.ipopt.tol must be > 0, max_iter >= 1, stall_window >= 0 and stall_decrease "
                              "in (0, 1)")


@dataclasses.dataclass(frozen=True)
class FixedScheduleOptions:
    """A hand-chosen contact schedule (:mod:`cheetah_jax.solvers.fixed_schedule`); Ipopt from ``[solver.ipopt]``."""

    schedule: str = ""  # one letter per phase: D both feet, F front only, H hind only, . flight (e.g. "H.F." a bound)
    backend: Literal["ipopt", "jax"] = "ipopt"  # Ipopt ([solver.ipopt]) or our JAX interior point

    def validate(self) -> None:
        try:
            parse_sequence(self.schedule)
        except ValueError as exc:
            raise ConfigError(f"solver.fixed_schedule.{exc}") from None
