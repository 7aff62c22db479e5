"""A plan with a hand-chosen contact schedule: the program's NLP (``cheetah_jax.solvers.nlp``) with the contact
entries pinned (``program.with_fixed_contacts``), solved by Ipopt from ``program.initial_guess`` and re-checked
by the verifier. Used to give the Brax bridge a bounding gait, which the planners' cost does not choose.

    python experiments/fixed_schedule_plan.py configs/periodic.toml H.F. OUT.json --set task.speed=1.2

Schedule letters, one per phase: D both feet, F front only, H hind only, . flight.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from cheetah_jax import program
from cheetah_jax.config import ConfigError, load_plan_config, resolve_plan_config
from cheetah_jax.plan import make_plan, save_plan
from cheetah_jax.solvers import nlp
from cheetah_jax.verify import verify

LETTERS = {"D": (1, 1), "F": (1, 0), "H": (0, 1), ".": (0, 0)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("schedule", help="one letter per phase, e.g. H.F.")
    parser.add_argument("out")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    args = parser.parse_args(argv)
    cfg = resolve_plan_config(load_plan_config(args.config, args.overrides))
    problem = program.Problem.from_config(cfg)
    if len(args.schedule) != problem.n_phases or set(args.schedule) - set(LETTERS):
        raise ConfigError(f"schedule '{args.schedule}': give {problem.n_phases} letters from {sorted(LETTERS)}")
    schedule = np.array([LETTERS[c] for c in args.schedule], float)
    lower, upper = program.with_fixed_contacts(*program.variable_bounds(problem), schedule)
    built = nlp.build_nlp(problem)
    flat = lambda v: np.asarray(built.layout.flatten(v, program.NUMPY), float)  # noqa: E731
    result = nlp.solve(nlp.ipopt(built), built, program.initial_guess(problem, schedule),
                       lbx=flat(lower), ubx=flat(upper))
    plan = make_plan(cfg, result.variables, "feasible" if result.success else "no_solution", result.objective,
                     {"name": "ipopt_fixed_schedule", "schedule": args.schedule, "solve_time_s": result.solve_time_s,
                      "return_status": result.return_status, "command": " ".join(sys.argv)})
    check = verify(plan)
    plan.solver["verification"] = {"ok": check.ok}
    save_plan(args.out, plan)
    print(f"{result.return_status}: objective {result.objective:.4g}, verified {check.ok}, wrote {args.out}")
    return 0 if check.ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
