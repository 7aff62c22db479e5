import sys, json, time
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
from cheetah_jax.compilation import enable_compilation_cache
enable_compilation_cache()
from cheetah_jax import program
from cheetah_jax.config import load_plan_config
from cheetah_jax.robot import resolve_plan_config
from cheetah_jax.optim.solution import OptimStatus
from cheetah_jax.relaxed.second_order import fixed_contact as fc
from cheetah_jax.solvers.enumerate import all_schedules
from cheetah_jax.verify import verify_variables
cfg = resolve_plan_config(load_plan_config("configs/translate.toml"))
problem = program.Problem.from_config(cfg)
fcp = fc.fixed_contact_program(problem)
compiled, _ = fc.compiled_batch_solver(fcp, 1, fc.FIXED_CONTACT_OPTIONS)
out = {}
for w in [int(a) for a in sys.argv[1:]]:
    rows = {}
    for s in all_schedules(problem.n_phases):
        r = fc.solve_schedules(fcp, problem, [s], compiled, fc.FIXED_CONTACT_OPTIONS._replace(max_iter=150, stall_window=w))
        ok = bool(r.status[0] == 0) and verify_variables(problem, r.variables[0], 1e-5).ok
        rows[program.sequence_label(s)] = (OptimStatus(int(r.status[0])).name, int(r.iterations[0]), float(r.violation[0]), ok, float(r.cost[0]))
    out[w] = rows
    print(w, sum(v[1] for v in rows.values()), sum(v[3] for v in rows.values()), flush=True)
    json.dump(out, open('translate_schedules.json', 'w'))
