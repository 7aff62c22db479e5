"""Interrupted runs lose nothing: SIGKILL mid-way, resume, and the results equal an uninterrupted run's.

``cheetah-jax run`` (a 4-cell comparison on the tiny grid) and ``cheetah-jax train`` (tiny PPO and SAC runs) run as
child processes in their own session; a kill takes the whole process group, as a scheduler or a closed terminal
does. Ctrl-C (SIGINT to the group) stops either with exit 130 and one line that says how to resume.
"""

from __future__ import annotations

import json
import os
import pickle
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def tiny_comparison(name: str, phases: int) -> str:
    """A comparison config of one tiny translate task (``phases`` x 3 knots); its solvers are appended."""
    return f"""
[experiment]
kind = "compare_solvers"
name = "{name}"
workers = 1
figures = false

[base.grid]
phases = {phases}
knots_per_phase = 3
min_phase_duration = 0.1
max_phase_duration = 0.5

[[tasks]]
name = "tiny"
set = ["task.kind='translate'", "task.distance=0.1", "task.duration=0.6"]
"""


COMPARISON = tiny_comparison("interrupt", phases=2) + """

[[solvers]]
label = "stand_still"
set = ["solver.name='fixed_schedule'", "solver.fixed_schedule.schedule='DD'", "solver.time_limit=600.0"]

[[solvers]]
label = "ipopt"
set = ["solver.name='ipopt'", "solver.time_limit=600.0", "solver.relaxed.starts=2"]

# SCIP stops at a node limit, not the time limit: a node limit ends the search at the same place in every run
[[solvers]]
label = "scip"
exact = true
set = ["solver.name='scip'", "solver.time_limit=600.0", "solver.node_limit=30"]

[[solvers]]
label = "scip_from_fixed"
exact = true
start_from = "stand_still"
set = ["solver.name='scip'", "solver.time_limit=600.0", "solver.node_limit=30"]
"""

TRAINING = """
[run]
name = "tiny"
algo = "{algo}"
total_timesteps = 768
num_envs = 2
max_episode_steps = 50
out_dir = "{out}"
eval_every = 256
eval_episodes = 2
checkpoint_every = 256
net_arch = [32, 32]

[ppo]
n_steps = 64
batch_size = 64
n_epochs = 2

[sac]
buffer_size = 2000
batch_size = 32
gradient_steps = 1

[warmstart]
condition = "{condition}"
demos = {demos}

[warmstart.bc]
epochs = 2

[warmstart.dapg]
lambda1 = 0.9

[warmstart.rlpd]
critic_steps = 20
"""

#: What a comparison cell must reproduce (timings are not compared).
CELL_FIELDS = ("status", "objective", "verified", "max_violation", "contact_schedule", "failed_groups")


def start(argv: list[str], log: Path) -> subprocess.Popen:
    """``cheetah-jax ARGV`` in its own session (stdout piped line by line, stderr to ``log``)."""
    # SIGINT back to its default, as in a terminal: a suite started in the background (``cmd &`` in a script)
    # hands its children SIGINT ignored, and Python then never raises KeyboardInterrupt
    return subprocess.Popen([sys.executable, "-m", "cheetah_jax.cli", *argv], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=log.open("w"), start_new_session=True,
                            env={**os.environ, "JAX_PLATFORMS": "cpu"},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def finish(process: subprocess.Popen, log: Path) -> str:
    """Wait for a run that must succeed; returns the rest of its stdout."""
    out = process.stdout.read()
    assert process.wait(timeout=600) == 0, log.read_text()[-3000:]
    return out


def run_dir_of(process: subprocess.Popen) -> Path:
    line = process.stdout.readline()
    assert line.startswith("run directory: "), line
    return Path(line.split(": ", 1)[1].strip())


def wait_for(condition, process: subprocess.Popen, timeout: float = 900.0) -> None:
    """Poll ``condition`` while ``process`` runs; the timeout is one only a hang reaches (the machine may be busy)."""
    deadline = time.time() + timeout
    while not condition():
        assert process.poll() is None, f"the run ended (exit {process.returncode}) before it could be interrupted"
        assert time.time() < deadline, "timed out waiting for the run to get going"
        time.sleep(0.05)


def interrupt(process: subprocess.Popen, sig: int) -> int:
    os.killpg(process.pid, sig)
    return process.wait(timeout=600)


def cell_files(run_dir: Path) -> list[Path]:
    return sorted((run_dir / "cells").glob("*.json"))


def metrics(run_dir: Path) -> dict:
    cells = json.loads((run_dir / "metrics.json").read_text())["cells"]
    return {key: {field: cell.get(field) for field in CELL_FIELDS} for key, cell in cells.items()}


def every_json_parses(directory: Path) -> None:
    for path in directory.rglob("*.json"):
        json.loads(path.read_text())  # a half-written file raises here


@pytest.fixture(scope="module")
def comparison(tmp_path_factory) -> tuple[Path, Path, dict]:
    """The config, a results root, and the metrics of one uninterrupted run."""
    root = tmp_path_factory.mktemp("interruption")
    config = root / "compare.toml"
    config.write_text(COMPARISON)
    process = start(["run", str(config), "--results", str(root / "results")], root / "reference.log")
    run_dir = run_dir_of(process)
    finish(process, root / "reference.log")
    reference = metrics(run_dir)
    assert len(reference) == 4 and reference["tiny__stand_still"]["verified"]
    return config, root / "results", reference


def test_a_killed_comparison_resumes_to_the_uninterrupted_result(comparison, tmp_path):
    config, results, reference = comparison
    process = start(["run", str(config), "--results", str(results)], tmp_path / "killed.log")
    run_dir = run_dir_of(process)
    wait_for(lambda: len(cell_files(run_dir)) >= 1, process)
    interrupt(process, signal.SIGKILL)
    kept = {path: path.stat().st_mtime_ns for path in cell_files(run_dir)}
    assert 1 <= len(kept) < 4 and not (run_dir / "metrics.json").exists()
    every_json_parses(run_dir)

    started = json.loads((run_dir / "provenance.json").read_text())
    resumed = start(["run", str(config), "--resume", str(run_dir)], tmp_path / "resumed.log")
    assert run_dir_of(resumed) == run_dir
    assert f"resuming: {len(kept)} finished cells kept" in finish(resumed, tmp_path / "resumed.log")
    assert {path: path.stat().st_mtime_ns for path in kept} == kept  # finished cells were not run again
    every_json_parses(run_dir)
    assert metrics(run_dir) == reference
    provenance = json.loads((run_dir / "provenance.json").read_text())  # the start's, and the resume's beside it
    assert provenance["time_utc"] == started["time_utc"] and len(provenance["resumes"]) == 1
    assert provenance["resumes"][0]["git_revision"] == started["git_revision"]


def test_ctrl_c_stops_a_comparison_with_how_to_resume_and_the_resume_finishes_it(comparison, tmp_path):
    config, results, reference = comparison
    process = start(["run", str(config), "--results", str(results)], tmp_path / "interrupted.log")
    run_dir = run_dir_of(process)
    wait_for(lambda: len(cell_files(run_dir)) >= 1, process)
    assert interrupt(process, signal.SIGINT) == 130
    last = (tmp_path / "interrupted.log").read_text().strip().splitlines()[-1]
    assert last == f"interrupted: resume with cheetah-jax run {config} --resume {run_dir}"
    assert "Traceback" not in (tmp_path / "interrupted.log").read_text()
    every_json_parses(run_dir)

    resumed = start(shlex.split(last.split("resume with cheetah-jax ", 1)[1]), tmp_path / "resumed.log")
    assert run_dir_of(resumed) == run_dir
    finish(resumed, tmp_path / "resumed.log")
    assert metrics(run_dir) == reference


def evaluations(run_dir: Path) -> list[tuple]:
    """The evaluation curve of a run (its wall times left out)."""
    rows = json.loads((run_dir / "progress.json").read_text())["evaluations"]
    return [(r["timesteps"], r["mean_return"], r["std_return"], r["mean_forward_speed"]) for r in rows]


def train_config(directory: Path, algo: str = "ppo", condition: str = "scratch", demos: list[str] = ()) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    config = directory / "train.toml"
    config.write_text(TRAINING.format(out=directory / "runs", algo=algo, condition=condition,
                                      demos=json.dumps(list(demos))))
    return config


ENUMERATION = tiny_comparison("orphans", phases=3) + """
[[solvers]]
label = "enumerate"
exact = true
set = ["solver.name='enumerate'", "solver.enumerate.workers=2", "solver.time_limit=600.0"]
"""


def session_processes(session: int) -> dict[int, int]:
    """pid -> parent pid of every live process in ``session`` (from /proc)."""
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue  # ended while we looked
        state, ppid, sid = fields[0], int(fields[1]), int(fields[3])
        if sid == session and state != "Z":
            out[int(entry.name)] = ppid
    return out


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process table from /proc")
def test_a_run_killed_during_its_enumeration_leaves_no_process_behind(tmp_path):
    config = tmp_path / "enumerate.toml"
    config.write_text(ENUMERATION)
    process = start(["run", str(config), "--results", str(tmp_path / "results")], tmp_path / "killed.log")

    def enumeration_workers_started():  # the run's cell worker has started its own pool of workers
        tree = session_processes(process.pid)
        return any(tree.get(ppid) == process.pid for ppid in tree.values())

    wait_for(enumeration_workers_started, process)
    os.kill(process.pid, signal.SIGKILL)  # the parent alone, as `kill -9 PID` does: its workers are not signalled
    process.wait(timeout=60)
    deadline = time.time() + 60.0  # only a process that ignores its parent's death reaches this
    while session_processes(process.pid) and time.time() < deadline:
        time.sleep(0.1)
    assert session_processes(process.pid) == {}, (tmp_path / "killed.log").read_text()[-2000:]


@pytest.mark.slow  # three training processes each: about 2 minutes on a loaded 2-core machine
@pytest.mark.parametrize("algo, condition", [("ppo", "scratch"), ("ppo", "dapg"), ("sac", "rlpd")])
def test_a_killed_training_run_resumes_bit_for_bit(tmp_path, demo_paths, algo, condition):
    """The checkpoint holds the RNG, env and rollout state SB3's own files leave out (and dapg's term, rlpd's
    demonstration buffer), so the resumed run's evaluations equal the uninterrupted run's exactly (not merely
    approximately)."""
    reference_config = train_config(tmp_path / "reference", algo, condition, demo_paths)
    finish(start(["train", str(reference_config)], tmp_path / "reference.log"), tmp_path / "reference.log")
    reference = evaluations(tmp_path / "reference" / "runs" / f"tiny_{condition}_s0")
    assert [row[0] for row in reference] == [0, 256, 512, 768]

    config = train_config(tmp_path / "killed", algo, condition, demo_paths)
    run_dir = tmp_path / "killed" / "runs" / f"tiny_{condition}_s0"
    process = start(["train", str(config)], tmp_path / "killed.log")
    wait_for(lambda: (run_dir / "checkpoint.pkl").is_file(), process)
    interrupt(process, signal.SIGKILL)
    checkpoint = pickle.loads((run_dir / "checkpoint.pkl").read_bytes())
    assert checkpoint["progress"]["timesteps"] < 768  # killed mid-way
    every_json_parses(run_dir)

    finish(start(["train", str(config)], tmp_path / "resumed.log"), tmp_path / "resumed.log")
    assert "resuming" in (tmp_path / "resumed.log").read_text()
    assert evaluations(run_dir) == reference


def test_ctrl_c_stops_training_with_how_to_resume(tmp_path):
    config = train_config(tmp_path)
    run_dir = tmp_path / "runs" / "tiny_scratch_s0"
    overrides = ["--set", "run.checkpoint_every=128", "--set", "run.eval_every=768"]  # a checkpoint soon
    process = start(["train", str(config), *overrides], tmp_path / "interrupted.log")
    wait_for(lambda: (run_dir / "checkpoint.pkl").is_file(), process)
    assert interrupt(process, signal.SIGINT) == 130
    log = (tmp_path / "interrupted.log").read_text()
    again = shlex.join(["cheetah-jax", "train", str(config), *overrides])
    assert log.strip().splitlines()[-1] == (f"interrupted: resume with {again} (it continues from the last "
                                            f"checkpoint in {run_dir})")
    assert "Traceback" not in log
