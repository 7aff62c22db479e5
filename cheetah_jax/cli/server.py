"""A planning server: one long-lived process that keeps JAX and the compiled programs, so that a ``plan`` command
pays neither again.

Why: a second ``cheetah-jax plan`` process with a warm cache still spends about 2 s importing JAX and the solvers
and 0.6-1.5 s loading its saved programs (XLA deserialises the executables; the cost grows with their size), more
than Ipopt's whole solve (``results/latency/``). A process that stays up pays them once. ``cheetah-jax serve``
starts one; while it listens, ``cheetah-jax plan`` and ``cheetah-jax verify`` send it their command line instead of
running it, and print what it prints. Nothing else changes: the server runs the same :func:`cheetah_jax.cli.run_command`
in the client's working directory, writes the same files, and the client exits with the command's exit code.

**Which server.** The socket is ``<cache folder>/server/<key>.sock`` (:func:`socket_path`, the folder of
:func:`cheetah_jax.compilation.cache_dir`). The key (:func:`code_key`) hashes the package's files, the Python
executable and every ``JAX_*``, ``XLA_*`` and ``CHEETAH_JAX_*`` environment variable (but the cache folder's, which
the socket's place already says, and ``CHEETAH_JAX_SERVER``), so a client whose code or
settings differ from the server's never reaches it (it runs the command itself), and a server left over from an
edit simply idles out. ``CHEETAH_JAX_SERVER=off`` keeps a command in its own process.

**Protocol** (one connection per command, one command at a time): the client sends one JSON line
``{"argv": [...], "cwd": "...", "client_s": seconds}`` (``client_s``: its own age, recorded as the command's
``imports`` phase), the server answers with JSON lines ``{"stream": "out" | "err", "text": "..."}`` and ends with
``{"exit": code}``. Output written by C libraries straight to file descriptor 1 or 2 (not Python's ``sys.stdout``)
stays in the server's own log. A client interrupted by Ctrl-C closes its connection; the server stops the command
at its next line of output.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import socket
import sys
import time
import traceback
from pathlib import Path
from typing import Callable

from cheetah_jax.compilation import CACHE_VARIABLE

SERVED_VERBS = ("plan", "verify")  # short commands that pay the per-process cost; long runs keep their own
SERVER_VARIABLE = "CHEETAH_JAX_SERVER"  # "off": never send a command to a server
SETTINGS_PREFIXES = ("JAX_", "XLA_", "CHEETAH_JAX_")  # environment variables that change what a command computes
PACKAGE = Path(__file__).resolve().parents[1]
MAX_SOCKET_PATH = 107  # bytes of an AF_UNIX path on Linux, without the terminating zero


class ServerError(RuntimeError):
    """The server cannot start here (says why and what to do)."""


def code_key() -> str:
    """What a server must share with a client to run its commands: a hash of the package's files (contents), the
    Python executable and the JAX / XLA / cheetah-jax environment variables (but the two that only say where the
    server is and whether to use it)."""
    digest = hashlib.sha256(f"{sys.executable}\n{sys.version}\n".encode())
    for path in sorted(PACKAGE.rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts:
            digest.update(f"{path.relative_to(PACKAGE)}\n".encode())
            digest.update(path.read_bytes())
    for name in sorted(os.environ):
        if name.startswith(SETTINGS_PREFIXES) and name not in (SERVER_VARIABLE, CACHE_VARIABLE):
            digest.update(f"{name}={os.environ[name]}\n".encode())
    return digest.hexdigest()[:12]


def socket_path(key: str | None = None) -> Path | None:
    """Where the server for this code listens; None while the compilation cache is off (it has no folder)."""
    from cheetah_jax.compilation import cache_dir

    folder = cache_dir()
    return None if folder is None else folder / "server" / f"{key or code_key()}.sock"


def forward(argv: list[str]) -> int | None:
    """Run the command ``argv`` on a server of this code, if one listens: its exit code, after printing its
    output here. None when there is none (the caller runs the command itself)."""
    if os.environ.get(SERVER_VARIABLE, "").strip().lower() == "off":
        return None
    path = socket_path()
    if path is None or not path.exists():
        return None
    connection = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        connection.connect(str(path))
    except OSError:  # a socket file left by a server that died: plan here
        connection.close()
        return None
    from cheetah_jax.phases import process_age

    with connection, connection.makefile("rw", encoding="utf-8") as stream:
        stream.write(json.dumps({"argv": argv, "cwd": os.getcwd(), "client_s": process_age()}) + "\n")
        stream.flush()
        try:
            for line in stream:
                message = json.loads(line)
                if "exit" in message:
                    return int(message["exit"])
                target = sys.stdout if message["stream"] == "out" else sys.stderr
                target.write(message["text"])
                target.flush()
        except KeyboardInterrupt:
            print("interrupted (the server stops the command at its next line of output)", file=sys.stderr)
            return 130
    print(f"error: the planning server at {path} closed the connection before the command ended (its own output "
          f"says why); run the command with {SERVER_VARIABLE}=off to keep it in this process", file=sys.stderr)
    return 1


class _ToClient:
    """A text stream that sends what is written to the client as ``{"stream": name, "text": ...}`` lines."""

    def __init__(self, stream, name: str):
        self._stream, self._name = stream, name

    def write(self, text: str) -> int:
        if text:
            self._stream.write(json.dumps({"stream": self._name, "text": text}) + "\n")
            self._stream.flush()
        return len(text)

    def flush(self) -> None:
        self._stream.flush()

    def isatty(self) -> bool:
        return False


@contextlib.contextmanager
def _logging_to(stream):
    """Point the root logger's stream handlers (the progress lines of :func:`cheetah_jax.io.log_progress`) at
    ``stream`` for the block."""
    handlers = [h for h in logging.getLogger().handlers if isinstance(h, logging.StreamHandler)]
    previous = [h.setStream(stream) for h in handlers]
    try:
        yield
    finally:
        for handler, old in zip(handlers, previous):
            handler.setStream(old)


def _request(stream) -> tuple[list[str], str, float | None]:
    """A client's command line, working directory and age, read from its one JSON line."""
    try:
        request = json.loads(stream.readline())
        return [str(a) for a in request["argv"]], str(request["cwd"]), request.get("client_s")
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"the planning server cannot read this request ({exc!r}): send one JSON line with "
                         "'argv' and 'cwd'") from exc


def handle(connection: socket.socket, run: Callable[..., int]) -> tuple[list[str], int]:
    """Run one client's command with ``run(argv, imports_s=...)`` (:func:`cheetah_jax.cli.run_command`); its argv and exit
    code (-1: the client went away before it ended)."""
    stream = connection.makefile("rw", encoding="utf-8")
    out, err = _ToClient(stream, "out"), _ToClient(stream, "err")
    here, argv = os.getcwd(), []
    try:
        try:
            argv, cwd, client_s = _request(stream)
            if not argv or argv[0] not in SERVED_VERBS:
                raise ValueError(f"the planning server runs only {list(SERVED_VERBS)}, not {argv[:1]}")
            os.chdir(cwd)
        except (ValueError, OSError) as exc:
            err.write(f"error: {exc}\n")
            code = 2
        else:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), _logging_to(err):
                try:
                    code = run(argv, imports_s=client_s, served=True)
                except SystemExit as exc:  # argparse: --help, or a wrong option
                    code = exc.code if isinstance(exc.code, int) else 2
                except (BrokenPipeError, ConnectionError):
                    raise
                except Exception:  # noqa: BLE001 - the client gets the traceback a local run would print
                    traceback.print_exc()
                    code = 1
        stream.write(json.dumps({"exit": code}) + "\n")
        stream.flush()
        return argv, code
    except (BrokenPipeError, ConnectionError):
        return argv, -1
    finally:
        os.chdir(here)
        with contextlib.suppress(OSError):
            stream.close()


def listening(path: Path) -> bool:
    """Whether a server accepts connections at ``path``."""
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        probe.connect(str(path))
        return True
    except OSError:
        return False
    finally:
        probe.close()


def serve(run: Callable[..., int], idle_s: float, announce: Callable[[str], None] = print,
          warm_up: Callable[[], None] = lambda: None) -> int:
    """Serve commands until ``idle_s`` seconds pass without one (or Ctrl-C); the number of commands served.
    ``warm_up()`` runs once the socket's place is checked, before the server listens (imports, say)."""
    path = socket_path()
    if path is None:
        raise ServerError("the compilation cache is off, and the server keeps its socket in the cache folder: "
                          "set CHEETAH_JAX_CACHE to a folder")
    if len(os.fsencode(path)) > MAX_SOCKET_PATH:
        raise ServerError(f"the socket path {path} is longer than {MAX_SOCKET_PATH} bytes: set CHEETAH_JAX_CACHE "
                          "to a shorter folder")
    if idle_s <= 0:
        raise ServerError(f"idle time {idle_s:g} s: give a positive number of seconds")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists():
        if listening(path):
            raise ServerError(f"a server for this code already listens at {path}")
        path.unlink()  # left by a server that died
    warm_up()
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    umask = os.umask(0o077)  # the socket is its user's only
    try:
        listener.bind(str(path))
    finally:
        os.umask(umask)
    listener.listen(8)
    listener.settimeout(idle_s)
    announce(f"serving {' and '.join(SERVED_VERBS)} commands at {path}; {idle_s:g} s without one ends it")
    served = 0
    try:
        while True:
            try:
                connection, _ = listener.accept()
            except socket.timeout:
                announce(f"idle for {idle_s:g} s: stopping after {served} commands")
                break
            started = time.perf_counter()
            with connection:
                connection.settimeout(None)
                argv, code = handle(connection, run)
            served += 1
            ended = "client gone" if code == -1 else f"exit {code}"
            announce(f"{time.strftime('%H:%M:%S')} {' '.join(argv)} -> {ended} in {time.perf_counter() - started:.2f} s")
    except KeyboardInterrupt:
        announce(f"interrupted: stopping after {served} commands")
    finally:
        listener.close()
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
    return served
