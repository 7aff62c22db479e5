"""Bonmin through CasADi, the solver family of the seed's own code: NLP branch-and-bound on the contact bits.

The program is the CasADi NLP of :mod:`cheetah_jax.solvers.nlp` with the contact entries declared discrete.
Bonmin's B-BB branches on fractional contacts and solves every node's continuous relaxation with Ipopt. Ipopt is
a local method and the program is nonconvex (bilinear rotation dynamics, trigonometric kinematics), so node
bounds are not valid lower bounds: Bonmin's result is a feasible plan with no optimality proof, and its
"infeasible" is a local verdict (the seed's notes record wrong infeasibility claims). Every report says so
through its ``guarantee``; a plan Bonmin calls optimal is reported as FEASIBLE.

Time limit: Bonmin checks its ``time_limit`` only between nodes, and one node's Ipopt solve can run far past it
(114-660 s on a 60 s limit in the comparison). Ipopt's ``max_wall_time`` does reach the node NLPs, but Bonmin
reads a node cut by it as infeasible and prunes it, so a tight node cap falsifies the search. Bonmin therefore
runs in a spawned child process (:mod:`cheetah_jax.solvers.child`), given the time left as its own ``time_limit``
(so it stops with its incumbent when it can), and killed at ``solver.time_limit`` + :func:`~cheetah_jax.solvers.nlp.deadline_slack` from the start
of :func:`solve`: the solve ends by then, and a killed one says ``no_solution`` (the incumbent dies with the
child) with a message naming the limit.
"""

from __future__ import annotations

import time

import casadi

from cheetah_jax import program
from cheetah_jax.io import silence_fd
from cheetah_jax.solvers import nlp
from cheetah_jax.solvers.child import solve_before
from cheetah_jax.solvers.diagnose import infeasibility_message
from cheetah_jax.solvers.output import SolverOutput, StartUse
from cheetah_jax.solvers.status import PlanStatus
from cheetah_jax.verify import verify_variables

GUARANTEE = "local NLP B&B (Ipopt at nodes): no optimality proof on the nonconvex continuous part"


def bonmin_options(solver_cfg, options, time_limit: float) -> dict:
    """CasADi options for Bonmin from ``[solver]`` and ``[solver.bonmin]``; Ipopt's tolerances as for plans."""
    bonmin = {
        "algorithm": options.algorithm,
        "time_limit": time_limit,
        "allowable_fraction_gap": solver_cfg.gap_limit,
        "num_resolve_at_root": options.resolves_at_root,
        "num_resolve_at_node": options.resolves_at_node,
        "random_generator_seed": solver_cfg.seed,
        "tol": nlp.IPOPT_DEFAULTS["ipopt.tol"],
        "constr_viol_tol": nlp.IPOPT_DEFAULTS["ipopt.constr_viol_tol"],
        "sb": "yes",
    }
    if solver_cfg.node_limit >= 0:
        bonmin["node_limit"] = solver_cfg.node_limit
    if not options.verbose:
        bonmin |= {"print_level": 0, "bb_log_level": 0, "nlp_log_level": 0}
    return {"bonmin": bonmin, "print_time": False}


def solve(problem: program.Problem, options, start: program.Variables | None, tol: float) -> SolverOutput:
    """Bonmin in a child process that is killed if it runs past the limit (see the module's notes)."""
    deadline = time.time() + options.time_limit
    return solve_before(
        _solve_here, (problem, options, start, tol, deadline), deadline, nlp.deadline_slack(options.time_limit),
        lambda: SolverOutput(
            None, PlanStatus.NO_SOLUTION, None, start=_start_use(start), guarantee=GUARANTEE,
            message=f"time limit of {options.time_limit:g} s hit: Bonmin was still inside a node solve and was "
                    "stopped; its incumbent, if any, is lost (raise solver.time_limit)"),
        start is not None)


def _start_use(start: program.Variables | None) -> StartUse:
    return StartUse(True, accepted=True, mode="initial point of the root NLP") if start is not None else StartUse(False)


def _solve_here(problem: program.Problem, options, start: program.Variables | None, tol: float,
                deadline: float) -> SolverOutput:
    bonmin = options.bonmin
    problem_nlp = nlp.build_nlp(problem)
    time_left = max(deadline - time.time(), 1e-3)
    solver = casadi.nlpsol("bonmin_plan", "bonmin", problem_nlp.problem(),
                           {"discrete": problem_nlp.discrete, **bonmin_options(options, bonmin, time_left)})
    guess = start if start is not None else program.initial_guess(problem)
    with silence_fd(1, enabled=not bonmin.verbose):  # Bonmin prints node logs whatever its print levels say
        result = nlp.solve(solver, problem_nlp, guess)
    status = map_status(result.return_status, lambda: verify_variables(problem, result.variables, tol).ok)
    found = status.has_plan
    return SolverOutput(
        result.variables if found else None, status, result.objective if found else None,
        start=_start_use(start), guarantee=GUARANTEE,
        message=infeasibility_message(problem, local=True) if status is PlanStatus.INFEASIBLE
        else f"Bonmin's time or node limit hit (solver.time_limit = {options.time_limit:g} s)"
        if result.return_status == "LIMIT_EXCEEDED" else None,
        details={"bonmin_status": result.return_status, "bonmin_time_s": result.solve_time_s})


def map_status(bonmin_status: str, has_verified_plan) -> PlanStatus:
    """Our status for Bonmin's; ``has_verified_plan()`` decides whether a limit left an incumbent."""
    if bonmin_status == "SUCCESS":
        return PlanStatus.FEASIBLE  # "optimal" only relative to Ipopt's local node solutions
    if bonmin_status == "INFEASIBLE":
        return PlanStatus.INFEASIBLE
    if bonmin_status in ("LIMIT_EXCEEDED", "USER_INTERRUPT"):
        return PlanStatus.TIME_LIMIT if has_verified_plan() else PlanStatus.NO_SOLUTION
    return PlanStatus.ERROR  # MINLP_ERROR, CONTINUOUS_UNBOUNDED
