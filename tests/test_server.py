"""The planning server (``cheetah-jax serve``): a served command prints, writes and exits as a local one; a client
of other code or settings, or one that finds only a dead server's socket, runs the command itself."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from cheetah_jax import phases
from cheetah_jax.cli import server
from conftest import ROOT

TINY_PLAN = ["plan", "configs/tiny.toml", "--solver", "fixed_schedule", "--set", "solver.fixed_schedule.schedule='DD'",
             "--set", "solver.fixed_schedule.backend='ipopt'"]
START_TIMEOUT_S = 300.0  # a bound for a hung server only: no verdict depends on how fast it starts


def cli(args, env, **kwargs):
    return subprocess.run([sys.executable, "-m", "cheetah_jax.cli", *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, **kwargs)


def wait_for(path: Path, process: subprocess.Popen) -> None:
    started = time.monotonic()
    while not server.listening(path):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() - started < START_TIMEOUT_S, "the server never listened"
        time.sleep(0.2)


@pytest.fixture(scope="module")
def short_cache():
    """A cache folder with a short path (a Unix socket's path holds at most 107 bytes)."""
    with tempfile.TemporaryDirectory(prefix="cj", dir="/tmp") as folder:
        yield folder


def test_a_served_command_prints_writes_and_exits_as_a_local_one(short_cache, tmp_path):
    env = dict(os.environ, CHEETAH_JAX_CACHE=short_cache)
    local = dict(env, CHEETAH_JAX_SERVER="off")
    here = cli([*TINY_PLAN, "--out", str(tmp_path / "local")], local)
    path = Path(short_cache) / "server" / f"{_key(env)}.sock"
    process = subprocess.Popen([sys.executable, "-m", "cheetah_jax.cli", "serve", "--idle", "600"], cwd=ROOT, env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        wait_for(path, process)
        served = cli([*TINY_PLAN, "--out", str(tmp_path / "served")], env)
        assert served.returncode == here.returncode == 0, served.stderr
        kept = [line for line in here.stdout.splitlines() if line.split()[0] in ("status", "objective", "verified")]
        assert kept and all(line in served.stdout.splitlines() for line in kept)
        record = json.loads((tmp_path / "served" / "plan.json").read_text())["solver"]["phases"]
        assert [e["pid"] for e in record["events"] if e["event"] == "served"] == [process.pid]
        assert "imports" in record["totals_s"]  # the client's own start, recorded by the server
        assert not any(e["event"] == "served" for e in
                       json.loads((tmp_path / "local" / "plan.json").read_text())["solver"]["phases"]["events"])

        wrong = cli(["plan", "configs/no_such_config.toml"], env)  # an error reaches the client as one line
        assert wrong.returncode == cli(["plan", "configs/no_such_config.toml"], local).returncode == 2
        assert wrong.stderr.count("\n") == 1 and wrong.stderr.startswith("error:")
        assert cli(["plan", "--no-such-option"], env).returncode == 2  # argparse's exit, not the server's end
        for garbage in (b"not json\n", b'{"argv": ["plan"], "cwd": "/no/such/folder"}\n',
                        b'{"argv": ["train"], "cwd": "/"}\n'):  # refused with one error line, the server still up
            assert [line.get("exit") for line in _raw_request(path, garbage)] == [None, 2]
        assert server.listening(path)
    finally:
        process.send_signal(signal.SIGINT)
        log = process.communicate(timeout=60)[0]
    assert not path.exists(), "the server left its socket behind"
    assert "plan configs/tiny.toml" in log and "-> exit 0" in log and "-> exit 2" in log


def _raw_request(path: Path, line: bytes) -> list[dict]:
    """What the server answers to ``line``, sent as a client would."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as connection:
        connection.connect(str(path))
        connection.sendall(line)
        with connection.makefile("r", encoding="utf-8") as answer:
            return [json.loads(reply) for reply in answer]


def _key(env: dict) -> str:
    """The code key as a client with ``env`` computes it."""
    code = "from cheetah_jax.cli import server; print(server.code_key())"
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                          check=True).stdout.strip()


def test_the_key_follows_the_code_and_the_settings(tmp_path, monkeypatch):
    (tmp_path / "module.py").write_text("x = 1\n")
    monkeypatch.setattr(server, "PACKAGE", tmp_path)
    first = server.code_key()
    monkeypatch.setenv("CHEETAH_JAX_SERVER", "on")
    monkeypatch.setenv("CHEETAH_JAX_CACHE", str(tmp_path))
    assert server.code_key() == first  # where the server is and whether to use it are no settings of the computation
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_parallel_codegen_split_count=1")
    flagged = server.code_key()
    assert flagged != first
    (tmp_path / "module.py").write_text("x = 2\n")
    assert server.code_key() not in (first, flagged)


def test_no_server_or_a_dead_ones_socket_leaves_the_command_here(tmp_path, monkeypatch):
    monkeypatch.setenv("CHEETAH_JAX_CACHE", str(tempfile.mkdtemp(prefix="cj", dir="/tmp")))
    assert server.forward(["verify", "plan.json"]) is None
    path = server.socket_path()
    path.parent.mkdir(parents=True)
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    dead.bind(str(path))
    dead.close()  # the file stays, nobody listens
    assert path.exists() and server.forward(["verify", "plan.json"]) is None
    monkeypatch.setenv("CHEETAH_JAX_SERVER", "off")
    assert server.forward(["verify", "plan.json"]) is None


def test_serve_explains_what_it_cannot_do(tmp_path):
    off = cli(["serve"], dict(os.environ, CHEETAH_JAX_CACHE="off"))
    assert off.returncode == 2 and off.stderr.startswith("error:") and "CHEETAH_JAX_CACHE" in off.stderr
    deep = tmp_path / ("x" * 120)
    long_path = cli(["serve"], dict(os.environ, CHEETAH_JAX_CACHE=str(deep)))
    assert long_path.returncode == 2 and "shorter folder" in long_path.stderr


def test_process_age_counts_from_the_process_start():
    """A child's age, read 0.3 s after its start, lies between 0.3 s and the time the parent saw pass (to /proc's
    10 ms ticks): the boot time in whole seconds once added up to 1 s to every command's imports."""
    code = "import time; time.sleep(0.3); from cheetah_jax.phases import process_age; print(process_age())"
    started = time.monotonic()
    age = float(subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                               check=True).stdout)
    assert 0.3 <= age <= time.monotonic() - started + 0.02
    assert phases.process_age() > 0
