"""spawn_server when the port it picked is taken before the server binds it (the race between
free_port() closing its socket and uvicorn binding the number)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from sim_runner import launcher

pytestmark = pytest.mark.e2e
ROOT = Path(__file__).resolve().parents[2]
ENV = {"VLV_UNTRAINED": "1", "VLV_UNTRAINED_INPUT_SIZE": "32", "VLV_LOG_LEVEL": "warning"}


@pytest.fixture
def taken() -> Iterator[int]:
    """A loopback port someone else listens on."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield s.getsockname()[1]


def test_a_port_taken_in_the_race_is_replaced(
    taken: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    picks = iter([taken])
    real = launcher.free_port
    monkeypatch.setattr(
        launcher, "free_port", lambda host="127.0.0.1": next(picks, None) or real(host)
    )
    with launcher.spawn_server(tmp_path, ENV) as server:
        assert not server.url.endswith(f":{taken}")
        assert httpx.get(f"{server.url}/readyz", timeout=10).json() == {"status": "ready"}
    first_log = (tmp_path / f"server-{taken}.log").read_text().lower()
    assert "the port is in use" in first_log  # the first start did lose the race


def test_a_taken_port_asked_for_is_an_error_naming_it(taken: int, tmp_path: Path) -> None:
    with pytest.raises(RuntimeError, match=f"port {taken} on 127.0.0.1 is taken") as err:
        launcher.spawn_server(tmp_path, ENV, port=taken)
    assert "the port is in use" in str(err.value)


def test_sigterm_to_the_parent_stops_its_server_too(tmp_path: Path) -> None:
    """A run killed with SIGTERM (a scheduler's stop, `kill PID`) stops the server it spawned:
    without the handler the default action ended the parent at once and the server lived on,
    an orphan holding its port."""
    script = (
        "import sys, time\n"
        "from pathlib import Path\n"
        "from sim_runner.launcher import spawn_server\n"
        f"with spawn_server(Path({str(tmp_path)!r}), {ENV!r}) as s:\n"
        "    print(s.process.pid, s.url, flush=True)\n"
        "    time.sleep(120)\n"
    )
    parent = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, cwd=ROOT
    )
    try:
        pid, url = parent.stdout.readline().split()  # the server is ready once this is printed
        assert httpx.get(f"{url}/readyz", timeout=10).status_code == 200
        parent.send_signal(signal.SIGTERM)
        assert parent.wait(timeout=30) == 128 + signal.SIGTERM
        with pytest.raises(ProcessLookupError):
            os.kill(int(pid), 0)  # reaped by the parent: gone, not a zombie or an orphan
        with pytest.raises(httpx.TransportError):
            httpx.get(f"{url}/readyz", timeout=2)
    finally:
        parent.kill()
        parent.wait(timeout=10)
