"""Start ``python -m service`` as a child process on a free loopback port, and stop it.

Used by the end-to-end tests, the benchmarks and the sim runner's ``--server``-less mode.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType

import httpx

_ROOT = Path(__file__).resolve().parents[1]


def _terminated(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port nobody listens on right now."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


@dataclass
class ServerProcess:
    """A running server: its base URL, process and log file."""

    url: str
    process: subprocess.Popen[bytes]
    log_path: Path
    _previous_sigterm: object = field(default=None, repr=False)

    def log(self, tail: int = 4000) -> str:
        return self.log_path.read_text(errors="replace")[-tail:]

    def stop(self, timeout_s: float = 15.0) -> None:
        """SIGTERM (graceful: in-flight requests finish), then SIGKILL after ``timeout_s``."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=5)

    def __enter__(self) -> ServerProcess:
        # SIGTERM's default action ends this process without unwinding, which would leave the
        # server running with no one to stop it: inside the with block it exits as SystemExit,
        # so __exit__ stops the server first.
        if threading.current_thread() is threading.main_thread():
            self._previous_sigterm = signal.signal(signal.SIGTERM, _terminated)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            self.stop()
        finally:
            if self._previous_sigterm is not None:
                signal.signal(signal.SIGTERM, self._previous_sigterm)
                self._previous_sigterm = None


#: What uvicorn logs when the port it was given is taken (errno 98 / 48 / WSAEADDRINUSE).
_PORT_TAKEN = (
    "address already in use",
    "only one usage of each socket address",
    "the port is in use",
)
#: Fresh ports tried when a free_port() was taken by someone else before the server bound it.
_PORT_TRIES = 5


def spawn_server(
    log_dir: Path,
    env: dict[str, str] | None = None,
    *,
    host: str = "127.0.0.1",
    port: int | None = None,
    ready_timeout_s: float = 120.0,
    module: str = "service",
) -> ServerProcess:
    """Start the server with extra ``VLV_*`` variables and wait (bounded) until /readyz is 200.

    Without ``port`` a free one is picked; between picking it and the server binding it another
    process may take it, and then the server is started again on a fresh port (a few times).
    module: what ``python -m`` runs (one that takes the server's ``--host`` and ``--port``).
    """
    log_dir.mkdir(parents=True, exist_ok=True)
    deadline = time.monotonic() + ready_timeout_s
    for _ in range(1 if port else _PORT_TRIES):
        server = _start(log_dir, env, host, port or free_port(host), module)
        if _wait_ready(server, deadline, ready_timeout_s) == "ready":
            return server
    if port:
        raise RuntimeError(f"port {port} on {host} is taken:\n{server.log()}")
    raise RuntimeError(f"the server lost its port {_PORT_TRIES} times in a row:\n{server.log()}")


def _start(
    log_dir: Path, env: dict[str, str] | None, host: str, port: int, module: str
) -> ServerProcess:
    log_path = log_dir / f"server-{port}.log"
    with log_path.open("wb") as log:
        process = subprocess.Popen(
            [sys.executable, "-m", module, "--host", host, "--port", str(port)],
            cwd=_ROOT,
            env={**os.environ, **(env or {})},
            stdout=log,
            stderr=subprocess.STDOUT,
        )
    return ServerProcess(f"http://{host}:{port}", process, log_path)


def _wait_ready(server: ServerProcess, deadline: float, budget_s: float) -> str:
    """ "ready" once /readyz is 200, "port taken" if the server exited because its port was
    taken; RuntimeError if it exited otherwise or is not ready by the deadline."""
    while time.monotonic() < deadline:
        if server.process.poll() is not None:
            if any(words in server.log().lower() for words in _PORT_TAKEN):
                return "port taken"
            code = server.process.returncode
            raise RuntimeError(f"server exited with code {code}:\n{server.log()}")
        try:
            if httpx.get(f"{server.url}/readyz", timeout=2).status_code == 200:
                return "ready"
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    server.stop()
    raise RuntimeError(f"server not ready within {budget_s} s:\n{server.log()}")
