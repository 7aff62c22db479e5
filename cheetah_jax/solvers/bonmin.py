"""Bonmin through CasADi, the solver family of the seed's own code: NLP branch-and-bound on the contact bits.

The program is the CasADi NLP of :mod:`cheetah_jax.solvers.nlp` with the contact entries declared discrete.
Bonmin's B-BB branches on fractional contacts and solves every node's continuous relaxation with Ipopt. Ipopt is
a local method and the program is nonconvex (bilinear rotation dynamics, trigonometric kinematics), so node
bounds are not valid lower bounds: Bonmin's result is a feasible plan with no optimality proof, and its
"infeasible" is a local verdict (the seed's notes record wrong infeasibility claims). Every report says so
through its ``guarantee``; a plan Bonmin calls optimal is reported as FEASIBLE.

A start plan (a comparison's ``start_from``) is the root NLP's initial point, and if the verifier certifies it,
Bonmin's incumbent too: CasADi's interface takes no integer solution, so the plan's cost goes to Bonmin as its
``cutoff`` (Bonmin then looks only for better plans), and if Bonmin finds none, the plan returned is the start,
kept, and the message says so (as SCIP keeps a start it is given). A killed child then still returns the start.

Node NLPs: at most ``[solver.bonmin] node_iterations`` Ipopt iterations each (Ipopt's ``max_iter``), and a node
Ipopt leaves unsolved is fathomed (``nlp_failure_behavior = fathom``; Bonmin's default "stop" ends the whole search
at the first one). At Ipopt's 3,000 iterations one infeasible node of the gap task ran past a 120 s limit, and a
node cut short is at worst a subtree left unexplored, which the local guarantee already allows.

Time limit: Bonmin checks its ``time_limit`` only between nodes, and counts it in CPU seconds of its own process
(Cbc's clock): on the shared machine at load 5 a Bonmin limit of 90 s took 212 s of wall time. Bonmin therefore
runs in a spawned child process (:mod:`cheetah_jax.solvers.child`), given as its ``time_limit`` the wall time left
at the CPU share the child got while building the NLP (:func:`cpu_seconds_left`), so it stops with its incumbent
when it can, and killed at ``solver.time_limit`` + :func:`~cheetah_jax.solvers.nlp.deadline_slack` from the start
of :func:`solve` (if the share fell after the build, or inside Bonmin's feasibility pump at the root, which ran
for minutes on the step task): the solve ends by then, and a killed one says
``no_solution`` (Bonmin's own incumbent dies with the child; a certified start survives) with a message naming
the limit.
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
CPU_MARGIN = 0.9  # of the CPU seconds the measured share promises (the share can fall after the measurement)
MIN_CPU_SHARE = 0.05  # a floor for the measured share (a child that slept through its build measures ~0)


def cpu_seconds_left(deadline: float, since_wall: float, since_cpu: float) -> float:
    """Bonmin's ``time_limit`` (CPU seconds) for the wall time left until ``deadline``: that time at this
    process's CPU share since ``since_wall`` (``time.time()``) and ``since_cpu`` (``time.process_time()``), clipped
    to [:data:`MIN_CPU_SHARE`, 1], times :data:`CPU_MARGIN`."""
    now = time.time()
    share = (time.process_time() - since_cpu) / max(now - since_wall, 1e-9)
    return max(deadline - now, 1e-3) * min(max(share, MIN_CPU_SHARE), 1.0) * CPU_MARGIN


def bonmin_options(solver_cfg, options, time_limit: float) -> dict:
    """CasADi options for Bonmin from ``[solver]`` and ``[solver.bonmin]`` (``time_limit`` in CPU seconds, see
    the module's notes); Ipopt's tolerances as for plans."""
    bonmin = {
        "algorithm": options.algorithm,
        "time_limit": time_limit,
        "variable_selection": options.variable_selection,
        "nlp_failure_behavior": "fathom",
        "max_iter": options.node_iterations,
        "allowable_fraction_gap": solver_cfg.gap_limit,
        "num_resolve_at_root": options.resolves_at_root,
        "num_resolve_at_node": options.resolves_at_node,
        "random_point_type": "Andreas",  # resolves start from the initial point, perturbed (Bonmin's default:
        # uniform between the variable bounds, far from any motion of the cheetah)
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
    start_use = offer_start(problem, start, tol)
    return solve_before(
        _solve_here, (problem, options, start, start_use, tol, deadline), deadline,
        nlp.deadline_slack(options.time_limit), lambda: _killed(options, start, start_use), start is not None)


def offer_start(problem: program.Problem, start: program.Variables | None, tol: float) -> StartUse:
    """What Bonmin makes of a start plan: always the root NLP's initial point, and the incumbent too (its cost as
    Bonmin's ``cutoff``) if the verifier certifies it on this problem."""
    if start is None:
        return StartUse(False)
    try:
        check = verify_variables(problem, start, tol)
    except (TypeError, ValueError, IndexError) as exc:
        return StartUse(True, accepted=False, reason=f"start plan does not fit this problem: {exc}")
    if not check.ok:
        return StartUse(True, accepted=True, mode="initial point of the root NLP",
                        reason=f"not an incumbent: the verifier rejects it ({', '.join(check.failed_groups)})")
    return StartUse(True, accepted=True, mode="initial point of the root NLP and incumbent (Bonmin's cutoff)",
                    objective=float(program.objective(problem, start, program.NUMPY)))


def _keeps_start(start_use: StartUse) -> bool:
    return start_use.objective is not None


def _killed(options, start: program.Variables | None, start_use: StartUse) -> SolverOutput:
    limit = (f"time limit of {options.time_limit:g} s hit: Bonmin was still inside an Ipopt solve (a node's or its "
             "root feasibility pump's) and was stopped; its own incumbent, if any, is lost")
    if _keeps_start(start_use):
        return SolverOutput(start, PlanStatus.TIME_LIMIT, start_use.objective, start=start_use, guarantee=GUARANTEE,
                            message=f"{limit}: the plan is its start, kept")
    return SolverOutput(None, PlanStatus.NO_SOLUTION, None, start=start_use, guarantee=GUARANTEE,
                        message=f"{limit} (raise solver.time_limit)")


def _solve_here(problem: program.Problem, options, start: program.Variables | None, start_use: StartUse,
                tol: float, deadline: float) -> SolverOutput:
    bonmin = options.bonmin
    since_wall, since_cpu = time.time(), time.process_time()
    problem_nlp = nlp.build_nlp(problem)
    cpu_limit = cpu_seconds_left(deadline, since_wall, since_cpu)
    casadi_options = bonmin_options(options, bonmin, cpu_limit)
    if _keeps_start(start_use):
        casadi_options["bonmin"]["cutoff"] = start_use.objective  # Bonmin looks only for better plans
    solver = casadi.nlpsol("bonmin_plan", "bonmin", problem_nlp.problem(),
                           {"discrete": problem_nlp.discrete, **casadi_options})
    guess = start if start_use.accepted else program.initial_guess(problem)
    with silence_fd(1, enabled=not bonmin.verbose):  # Bonmin prints node logs whatever its print levels say
        result = nlp.solve(solver, problem_nlp, guess)
    status = map_status(result.return_status, lambda: verify_variables(problem, result.variables, tol).ok)
    details = {"bonmin_status": result.return_status, "bonmin_time_s": result.solve_time_s,
               "bonmin_cpu_limit_s": cpu_limit}
    limit = (f"Bonmin's time or node limit hit (solver.time_limit = {options.time_limit:g} s, given to Bonmin as "
             f"{cpu_limit:.0f} CPU seconds)" if result.return_status == "LIMIT_EXCEEDED" else None)
    if status.has_plan:
        return SolverOutput(result.variables, status, result.objective, start=start_use, guarantee=GUARANTEE,
                            message=limit, details=details)
    if _keeps_start(start_use) and status is not PlanStatus.ERROR:  # none better than the start: it stays
        return SolverOutput(start, PlanStatus.TIME_LIMIT if limit else PlanStatus.FEASIBLE, start_use.objective,
                            start=start_use, guarantee=GUARANTEE, details=details,
                            message=f"Bonmin found no plan better than its start (cost {start_use.objective:.6g}); "
                                    f"the plan is its start, kept{f' ({limit})' if limit else ''}")
    return SolverOutput(
        None, status, None, start=start_use, guarantee=GUARANTEE, details=details,
        message=infeasibility_message(problem, local=True) if status is PlanStatus.INFEASIBLE else limit)


def map_status(bonmin_status: str, has_verified_plan) -> PlanStatus:
    """Our status for Bonmin's; ``has_verified_plan()`` decides whether a limit left an incumbent."""
    if bonmin_status == "SUCCESS":
        return PlanStatus.FEASIBLE  # "optimal" only relative to Ipopt's local node solutions
    if bonmin_status == "INFEASIBLE":
        return PlanStatus.INFEASIBLE
    if bonmin_status in ("LIMIT_EXCEEDED", "USER_INTERRUPT"):
        return PlanStatus.TIME_LIMIT if has_verified_plan() else PlanStatus.NO_SOLUTION
    return PlanStatus.ERROR  # MINLP_ERROR, CONTINUOUS_UNBOUNDED
