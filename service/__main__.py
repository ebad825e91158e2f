"""``python -m service [--host H] [--port P]``: run the server with uvicorn.

On SIGTERM the server stops accepting connections at once, lets in-flight requests finish for
up to ``VLV_SHUTDOWN_GRACE_S`` (then cancels them), runs the app's shutdown (batcher, session
store) and exits with status 0. The grace is a hard bound: work still running on a worker
thread then (a thread cannot be cancelled) does not hold the process; a warning names the
requests cut off, and the process exits at most ``HARD_EXIT_MARGIN_S`` after the grace.
Unusable settings (a VLV_* value of the wrong type or range, API keys, session store) exit
with status 1 and a one-line reason, and so does an address it cannot listen on (the port
taken, a host that is not this machine's): the socket is bound first, before the model starts
loading, so such a server exits at once.
"""

from __future__ import annotations

import argparse
import errno
import logging
import os
import signal
import socket
import sys
import threading
import time
from types import FrameType
from typing import TYPE_CHECKING

import uvicorn
from pydantic import ValidationError

from service.config import Settings
from service.connections import protocol_settings
from service.inference.runtimes.names import RUNTIME_CHOICES
from service.logs import configure_logging
from service.middleware import CANCELLED, IN_FLIGHT

if TYPE_CHECKING:
    from fastapi import FastAPI

log = logging.getLogger("service")

#: After the grace, the app's own shutdown (batcher, session store) gets this much more.
HARD_EXIT_MARGIN_S = 5.0


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m service",
        description="Serve the VLV semantic-navigation API. Settings come from VLV_* variables.",
    )
    parser.add_argument("--host", help="interface to bind (VLV_HOST, default 127.0.0.1)")
    parser.add_argument("--port", type=int, help="TCP port (VLV_PORT, default 8000)")
    parser.add_argument("--checkpoint", help="Q-network checkpoint (VLV_CHECKPOINT)")
    parser.add_argument(
        "--runtime",
        choices=RUNTIME_CHOICES,
        help="model runtime (VLV_RUNTIME, default auto)",
    )
    args = parser.parse_args(argv)
    overrides = {k: v for k, v in vars(args).items() if v is not None}
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        sys.exit(f"python -m service: {settings_problem(exc)}")
    configure_logging(settings)
    sock = listening_socket(settings.host, settings.port)
    # The app (torch, the model's code) loads only once the address is known to be free.
    from service.app import create_app

    try:
        app = create_app(settings)
    except ValueError as exc:
        sys.exit(f"python -m service: {exc}")
    serve(app, settings, sock)


def listening_socket(host: str, port: int) -> socket.socket:
    """A TCP socket bound to host:port as uvicorn binds one (SO_REUSEADDR); SystemExit with a
    one-line reason when it cannot be."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            why = "the port is in use (another server there? choose one with --port or VLV_PORT)"
        else:
            why = exc.strerror or str(exc)
        sys.exit(f"python -m service: cannot listen on {host}:{port}: {why}")
    return sock


def settings_problem(exc: ValidationError) -> str:
    """One line naming each unusable VLV_* variable, its value and what is wrong with it."""
    problems = []
    for error in exc.errors():
        name = "VLV_" + "_".join(str(part) for part in error["loc"]).upper()
        value = error.get("input")
        problems.append(f"{name}={value!r}: {error['msg']}" if error["loc"] else error["msg"])
    return "; ".join(problems)


class _Server(uvicorn.Server):
    """uvicorn's server, whose exit signal also arms a watchdog: the grace is a hard bound."""

    def __init__(self, config: uvicorn.Config, grace_s: float) -> None:
        super().__init__(config)
        self._grace_s = grace_s
        self._watchdog: threading.Timer | None = None

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        if self._watchdog is None:
            self._watchdog = threading.Timer(self._grace_s + HARD_EXIT_MARGIN_S, _hard_exit)
            self._watchdog.daemon = True
            self._watchdog.start()
        super().handle_exit(sig, frame)


def serve(app: FastAPI, settings: Settings, sock: socket.socket | None = None) -> None:
    """Run app with uvicorn on sock (else the settings' host and port, bound here) until
    SIGTERM or SIGINT; exit 0."""
    sock = sock or listening_socket(settings.host, settings.port)
    config = uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level,
        log_config=None,  # configure_logging's handler serves uvicorn's loggers too
        access_log=False,  # ours (service.access) logs route templates, not raw paths
        timeout_graceful_shutdown=settings.shutdown_grace_s,
        # Robots and workers pause between calls (a scan, a slow step); a 5 s keep-alive races
        # with their connection pools and resets connections mid-request.
        timeout_keep_alive=settings.keep_alive_s,
        **protocol_settings(
            settings.header_timeout_s, settings.max_connections, settings.max_header_bytes
        ),
    )
    # uvicorn catches SIGTERM, shuts down gracefully, then raises the signal again under the
    # handler that was there before it: this one, so a clean shutdown exits 0, not -SIGTERM.
    signal.signal(signal.SIGTERM, _exit_cleanly)
    _Server(config, settings.shutdown_grace_s).run(sockets=[sock])
    _exit_cleanly(signal.SIGTERM, None)


def _cut_off(now: float) -> list[str]:
    requests = [*CANCELLED, *IN_FLIGHT.values()]
    return [f"{m} {path} ({now - t0:.1f} s)" for m, path, t0 in dict.fromkeys(requests)]


def _hard_exit() -> None:
    """The watchdog: the grace and its margin are over and the process is still here."""
    cut = _cut_off(time.perf_counter())
    log.warning(
        "shutdown took longer than the grace: exiting now, cutting off %d requests: %s",
        len(cut),
        ", ".join(cut) or "none (the app's shutdown hung)",
    )
    _exit_now()


def _exit_now() -> None:
    """Exit 0 without joining worker threads (a thread cannot be cancelled)."""
    _save_coverage()
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _save_coverage() -> None:
    """os._exit skips atexit: a server measured by coverage (the tests' --cov) saves it here."""
    coverage = sys.modules.get("coverage")
    current = coverage.Coverage.current() if coverage is not None else None
    if current is not None:
        current.stop()
        current.save()


def _exit_cleanly(signum: int, frame: FrameType | None) -> None:
    cut = _cut_off(time.perf_counter())
    if cut:
        log.warning("shut down with %d requests cut off by the grace: %s", len(cut), ", ".join(cut))
    # Worker threads of cut-off requests may still run: interpreter exit would wait for them.
    _exit_now()


if __name__ == "__main__":
    main()
