"""Bonmin through CasADi, the solver family of the seed's own code: NLP branch-and-bound on the contact bits.

The program is the CasADi NLP of :mod:`cheetah_jax.solvers.nlp` with the contact entries declared discrete.
Bonmin's B-BB branches on fractional contacts and solves every node's continuous relaxation with Ipopt. Ipopt is
a local method and the program is nonconvex (bilinear rotation dynamics, trigonometric kinematics), so node
bounds are not valid lower bounds: Bonmin's result is a feasible plan with no optimality proof, and its
"infeasible" is a local verdict (the seed's notes record wrong infeasibility claims). Every report says so
through ``info["guarantee"]``; a plan Bonmin calls optimal is reported as FEASIBLE.
"""

from __future__ import annotations

import casadi

from cheetah_jax import program
from cheetah_jax.solvers import nlp
from cheetah_jax.solvers.diagnose import infeasibility_message
from cheetah_jax.status import Status

GUARANTEE = "local NLP B&B (Ipopt at nodes): no optimality proof on the nonconvex continuous part"


def bonmin_options(solver_cfg, options) -> dict:
    """CasADi options for Bonmin from ``[solver]`` and ``[solver.bonmin]``; Ipopt's tolerances as for plans."""
    bonmin = {
        "algorithm": options.algorithm,
        "time_limit": solver_cfg.time_limit,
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


def solve(problem: program.Problem, cfg, start=None):
    from cheetah_jax.solvers import SolverOutput

    options = cfg.solver.bonmin
    problem_nlp = nlp.build_nlp(problem)
    solver = casadi.nlpsol("bonmin_plan", "bonmin", problem_nlp.problem(),
                           {"discrete": problem_nlp.discrete, **bonmin_options(cfg.solver, options)})
    guess = start.variables if start is not None and start.variables is not None else program.initial_guess(problem)
    with nlp.quiet_stdout(not options.verbose):
        result = nlp.solve(solver, problem_nlp, guess)
    info = {"guarantee": GUARANTEE, "bonmin_status": result.return_status, "bonmin_time_s": result.solve_time_s,
            "start": {"given": start is not None, "used_as": "initial point of the root NLP"}}
    status = map_status(result.return_status, lambda: nlp.verified(problem, cfg, result))
    if status is Status.INFEASIBLE:
        info["message"] = infeasibility_message(problem, local=True)
    if not status.has_plan:
        return SolverOutput(None, status, None, info)
    return SolverOutput(result.variables, status, result.objective, info)


def map_status(bonmin_status: str, has_verified_plan) -> Status:
    """Our status for Bonmin's; ``has_verified_plan()`` decides whether a limit left an incumbent."""
    if bonmin_status == "SUCCESS":
        return Status.FEASIBLE  # "optimal" only relative to Ipopt's local node solutions
    if bonmin_status == "INFEASIBLE":
        return Status.INFEASIBLE
    if bonmin_status in ("LIMIT_EXCEEDED", "USER_INTERRUPT"):
        return Status.TIME_LIMIT if has_verified_plan() else Status.NO_SOLUTION
    return Status.ERROR  # MINLP_ERROR, CONTINUOUS_UNBOUNDED
