"""SIGTERM's grace is a hard bound: a request stuck on a worker thread does not hold the process.

A real server process (service.__main__.serve, as `python -m service` runs it) with one extra
route whose worker thread sleeps for ten minutes; SIGTERM must end it within the grace plus the
app's shutdown margin, exit 0, and name the request it cut off.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import httpx
import pytest

from service.__main__ import HARD_EXIT_MARGIN_S

pytestmark = pytest.mark.e2e
ROOT = Path(__file__).resolve().parents[2]
GRACE_S = 1.0

SCRIPT = textwrap.dedent(
    """
    import asyncio, sys, time
    from service.__main__ import serve
    from service.app import create_app
    from service.config import Settings
    from service.logs import configure_logging

    settings = Settings(port=int(sys.argv[1]), shutdown_grace_s=float(sys.argv[2]),
                        untrained=True, untrained_input_size=32, torch_threads=1)
    configure_logging(settings)
    app = create_app(settings)

    @app.get("/hang")
    async def hang() -> None:
        await asyncio.to_thread(time.sleep, 600)

    serve(app, settings)
    """
)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_stuck_worker_thread_does_not_outlive_the_grace() -> None:
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-c", SCRIPT, str(port), str(GRACE_S)],
        cwd=ROOT,
        env={**os.environ, "VLV_LOG_LEVEL": "info"},
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 60
        while True:
            assert time.monotonic() < deadline, "the server did not start"
            try:
                if httpx.get(f"{url}/healthz", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                time.sleep(0.1)
        hung = threading.Thread(target=lambda: httpx.get(f"{url}/hang", timeout=60), daemon=True)
        hung.start()
        time.sleep(0.5)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=GRACE_S + HARD_EXIT_MARGIN_S + 20)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    err = proc.stderr.read() if proc.stderr else ""
    assert code == 0, err[-2000:]
    assert took < GRACE_S + HARD_EXIT_MARGIN_S + 2, f"exit took {took:.1f} s"
    assert "cut off" in err and "GET /hang" in err, err[-2000:]
