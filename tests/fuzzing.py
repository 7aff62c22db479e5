"""Seeded hostile input for the command line, and the one rule every outcome must obey.

A *case* is an argument list for ``cheetah-jax``. :func:`plan_cases` draws ``plan`` overrides (negative, zero,
huge, NaN, inf, wrong types, unknown keys, impossible combinations); :func:`file_cases` mutates or truncates
the files that ``verify``, ``compare``, ``demos``, ``train`` and ``evaluate`` read. :func:`judge` runs a case and
says whether it behaved: exit 2 with exactly one line ``error: ...`` on stderr (argparse's usage errors
name the verb first: ``cheetah-jax plan: error: ...``), or a normal exit whose plan (if
one was written and claims feasibility) passes the verifier. A traceback, another exit code, or a plan that
claims more than the verifier grants is a misbehaviour. ``tests/test_fuzz.py`` runs a fast slice;
``benchmarks/fuzz.py`` runs many cases in subprocesses with a timeout (a hang counts too) and writes
``results/reliability/fuzz.json``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import random
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "configs" / "tiny.toml"
PLAN = ROOT / "results" / "demos" / "plans" / "bound_v1.2" / "plan.json"
POLICY = ROOT / "results" / "warmstart" / "first_study_stock" / "best_ppo_scratch.zip"

NUMERIC_KEYS = [
    "task.distance", "task.duration", "task.speed", "grid.phases", "grid.knots_per_phase",
    "grid.min_phase_duration", "grid.max_phase_duration", "terrain.angle_deg", "robot.mass", "robot.pitch_inertia",
    "robot.gravity", "robot.friction", "robot.max_body_speed", "robot.max_foot_speed", "robot.max_pitch",
    "robot.stance_depth", "cost.force", "cost.pitch", "solver.time_limit", "solver.gap_limit", "solver.seed",
    "solver.node_limit", "solver.relaxed.starts", "solver.relaxed.penalty_start", "solver.relaxed.penalty_end",
    "solver.relaxed.tolerance", "solver.enumerate.max_sequences", "solver.enumerate.workers",
    "solver.ipopt.max_iter", "solver.ipopt.tol", "solver.scip.feasibility_tol",
]
HOSTILE_VALUES = ["-1", "0", "-0.0", "1e30", "1e308", "nan", "inf", "-inf", "'text'", "true", "[1, 2]", "{a = 1}",
                  "0.5", "3", "1e-12", "''"]
UNKNOWN_KEYS = ["task.distanse=0.3", "grid.phase=3", "nosection.key=1", "solver.relaxed.startz=2",
                "robot.mass.value=3", "solver=3", "task=1"]
IMPOSSIBLE = [
    ["task.distance=50.0", "task.duration=0.2"],
    ["terrain.kind='slope'", "terrain.angle_deg=89.0"],
    ["grid.phases=1", "grid.knots_per_phase=1"],
    ["task.kind='periodic'", "task.speed=40.0"],
    ["task.kind='hover'"],
    ["grid.min_phase_duration=0.5", "grid.max_phase_duration=0.4"],
    ["robot.box_size=[5.0, 5.0]"],
    ["robot.mjcf='no/such/file.xml'"],
    ["solver.name='fixed_schedule'", "solver.fixed_schedule.schedule='DX'"],
    ["solver.name='fixed_schedule'", "solver.fixed_schedule.schedule='DDD'"],
    ["solver.name='enumerate'", "grid.contact_per='knot'"],
    ["solver.name='enumerate'", "grid.phases=7", "task.duration=2.0"],
    ["solver.gap_limit=1e30"],  # once reached Bonmin, whose child process printed a traceback
    ["robot.max_body_speed=1e308"],  # once overflowed the big-M height in every enumeration worker
]
#: Solvers a fast case may run for real, with the limit that keeps it short.
FAST_SOLVERS = ["fixed_schedule", "ipopt", "scip", "enumerate", "bonmin"]


@dataclasses.dataclass(frozen=True)
class Case:
    name: str
    argv: tuple[str, ...]
    plan_dir: str | None = None  # where a plan case writes plan.json


@dataclasses.dataclass(frozen=True)
class Outcome:
    case: Case
    ok: bool
    why: str
    exit_code: int | None


def plan_cases(rng: random.Random, count: int, out: Path, solvers: list[str]) -> list[Case]:
    """``plan`` on the tiny config with hostile overrides; a solver per case, short time limits."""
    cases = []
    for i in range(count):
        kind = rng.choice(["value", "value", "unknown", "impossible"])
        if kind == "value":
            overrides = [f"{rng.choice(NUMERIC_KEYS)}={rng.choice(HOSTILE_VALUES)}"]
        elif kind == "unknown":
            overrides = [rng.choice(UNKNOWN_KEYS)]
        else:
            overrides = list(rng.choice(IMPOSSIBLE))
        solver = rng.choice(solvers)
        limits = ["solver.time_limit=3.0"] if not any(o.startswith("solver.time_limit") for o in overrides) else []
        schedule = (["solver.fixed_schedule.schedule='DD'"]
                    if solver == "fixed_schedule" and not any("schedule" in o for o in overrides) else [])
        argv = ["plan", str(TINY), "--solver", solver, "--out", str(out / f"plan{i}")]
        for item in [*limits, *schedule, *overrides]:
            argv += ["--set", item]
        cases.append(Case(f"plan/{solver}/{' '.join(overrides)}", tuple(argv), str(out / f"plan{i}")))
    return cases


def mutated_plans(rng: random.Random, out: Path) -> list[tuple[str, Path]]:
    """Copies of a committed plan file, each broken in one way."""
    data = json.loads(PLAN.read_text())
    mutations = {
        "nan_entry": lambda d: d["body"]["x"].__setitem__(rng.randrange(len(d["body"]["x"])), float("nan")),
        "short_array": lambda d: d["front"].__setitem__("fx", d["front"]["fx"][:-3]),
        "missing_key": lambda d: d.pop(rng.choice(["body", "config", "solver", "phase_durations", "front"])),
        "missing_body_key": lambda d: d["body"].pop("vx"),
        "wrong_format": lambda d: d.__setitem__("format", "cheetah-plan/99"),
        "half_contact": lambda d: d["hind"].__setitem__("contact", [0.5] * len(d["hind"]["contact"])),
        "string_in_array": lambda d: d["front"]["px"].__setitem__(0, "zero"),
        "config_unknown_key": lambda d: d["config"]["task"].__setitem__("distanse", 1.0),
        "config_bad_value": lambda d: d["config"]["grid"].__setitem__("phases", -2),
        "durations_negative": lambda d: d.__setitem__("phase_durations", [-0.1] * len(d["phase_durations"])),
        "not_an_object": lambda d: None,
        "inf_force": lambda d: d["front"]["fy"].__setitem__(0, float("inf")),
    }
    files = []
    for name, mutate in mutations.items():
        copy = json.loads(json.dumps(data))
        mutate(copy)
        path = out / f"mutated_{name}.json"
        path.write_text("[1, 2, 3]" if name == "not_an_object" else json.dumps(copy))
        files.append((name, path))
    truncated = out / "mutated_truncated.json"
    text = PLAN.read_text()
    truncated.write_text(text[: rng.randrange(10, len(text) - 10)])
    files.append(("truncated", truncated))
    binary = out / "mutated_binary.json"
    binary.write_bytes(bytes(rng.randrange(256) for _ in range(200)))
    files.append(("binary", binary))
    return files


def file_cases(rng: random.Random, out: Path) -> list[Case]:
    """``verify`` and ``compare`` on mutated plans; ``evaluate``, ``demos``, ``train`` and ``run`` on broken files."""
    cases = []
    for name, path in mutated_plans(rng, out):
        cases.append(Case(f"verify/{name}", ("verify", str(path))))
        cases.append(Case(f"compare/{name}", ("compare", str(PLAN), str(path), "--out", str(out / f"{name}.png"))))
    not_a_zip = out / "policy.zip"
    not_a_zip.write_text("this is not a policy")
    empty_zip = out / "empty.zip"
    empty_zip.write_bytes(b"PK\x05\x06" + b"\x00" * 18)
    for name, path in (("not_a_zip", not_a_zip), ("empty_zip", empty_zip), ("missing", out / "nope.zip")):
        cases.append(Case(f"evaluate/{name}", ("evaluate", str(path), "--episodes", "1", "--simulator", "brax")))
    cases.append(Case("evaluate/zero_episodes", ("evaluate", str(POLICY), "--episodes", "0")))
    cases.append(Case("evaluate/bad_render", ("evaluate", str(POLICY), "--render", str(out / "x.mp4"))))
    demos = out / "demos.toml"
    demos.write_text(f'[demos]\noutput = "{out / "demos"}"\nsteps = 1\n\n[[plan]]\nname = "x"\nfile = "{PLAN}"\n')
    cases.append(Case("demos/one_step", ("demos", str(demos))))
    demos_bad_plan = out / "demos_bad_plan.toml"
    demos_bad_plan.write_text(f'[demos]\noutput = "{out / "demos"}"\n\n[[plan]]\nname = "x"\n'
                              f'file = "{out / "mutated_half_contact.json"}"\n')
    cases.append(Case("demos/unverified_plan", ("demos", str(demos_bad_plan))))
    for name, text in (("unknown_section", "[runn]\nseed = 1\n"), ("bad_type", "[run]\nseed = 'one'\n"),
                       ("zero_envs", "[run]\nnum_envs = 0\n"), ("not_toml", "[run\n"),
                       ("bad_demos", f'[warmstart]\ncondition = "clone"\ndemos = ["{out / "missing*.npz"}"]\n')):
        path = out / f"train_{name}.toml"
        path.write_text(text)
        cases.append(Case(f"train/{name}", ("train", str(path))))
    for name, text in (("no_kind", "[experiment]\nname = 'x'\n"), ("unknown_kind", "[experiment]\nkind = 'x'\n"),
                       ("kind_not_table", "experiment = 3\n"),
                       ("no_studies", "[experiment]\nkind = 'warmstart'\n")):
        path = out / f"run_{name}.toml"
        path.write_text(text)
        cases.append(Case(f"run/{name}", ("run", str(path))))
    return cases


def judge(case: Case, exit_code: int | None, stderr: str, crashed: str | None = None) -> Outcome:
    """Whether ``case`` behaved, from its exit code and stderr (``crashed``: an uncaught exception's text)."""
    lines = [line for line in stderr.strip().splitlines() if line.strip()]
    if crashed:
        return Outcome(case, False, f"uncaught exception: {crashed.strip().splitlines()[-1]}", exit_code)
    if exit_code is None:
        return Outcome(case, False, "hung (killed at the timeout)", exit_code)
    if "Traceback (most recent call last)" in stderr:
        return Outcome(case, False, "printed a traceback", exit_code)
    if exit_code == 2:
        errors = [line for line in lines if line.startswith("error: ") or ": error: " in line]  # ours, argparse's
        if len(errors) != 1:
            return Outcome(case, False, f"exit 2 without exactly one 'error:' line: {lines[-3:]}", exit_code)
        return Outcome(case, True, errors[0], exit_code)
    if exit_code not in (0, 1):
        return Outcome(case, False, f"exit code {exit_code}", exit_code)
    if case.plan_dir is not None:
        return judge_plan(case, exit_code)
    return Outcome(case, True, f"exit {exit_code}", exit_code)


def judge_plan(case: Case, exit_code: int) -> Outcome:
    """A plan case that ran: its plan file must exist, and claim feasibility only if the verifier grants it."""
    from cheetah_jax.plan import load_plan
    from cheetah_jax.solvers.status import PlanStatus
    from cheetah_jax.verify import verify

    path = Path(case.plan_dir) / "plan.json"
    if not path.is_file():
        return Outcome(case, False, "ran but wrote no plan file", exit_code)
    plan = load_plan(path)
    claims = PlanStatus(plan.status).has_plan
    certified = verify(plan).ok
    if claims and not certified:
        return Outcome(case, False, f"plan claims '{plan.status}' but the verifier rejects it", exit_code)
    if (exit_code == 0) != certified:
        return Outcome(case, False, f"exit {exit_code} does not match the verdict (verified {certified})", exit_code)
    return Outcome(case, True, f"exit {exit_code}, status {plan.status}, verified {certified}", exit_code)


def run_in_process(case: Case) -> Outcome:
    """Run ``case`` through ``cheetah_jax.cli.main`` in this process (no timeout: for the fast slice)."""
    from cheetah_jax.cli import main

    stderr = io.StringIO()
    crashed = None
    exit_code: int | None = None
    with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(io.StringIO()):
        try:
            exit_code = main(list(case.argv))
        except SystemExit as exc:  # argparse's own usage errors
            exit_code = exc.code if isinstance(exc.code, int) else 2
        except Exception:  # noqa: BLE001 - exactly what the fuzzer looks for
            crashed = traceback.format_exc()
    return judge(case, exit_code, stderr.getvalue(), crashed)
