"""Operations over a real server process: JSON logs with request ids, graceful SIGTERM, the body
limit."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx
import numpy as np
import pytest

from client import encode_image
from sim_runner.launcher import ServerProcess, spawn_server

KEY = "ops-test-key-0123456789"
BASE_ENV = {
    "VLV_UNTRAINED": "true",
    "VLV_UNTRAINED_INPUT_SIZE": "32",
    "VLV_TORCH_THREADS": "1",
    "VLV_LOG_LEVEL": "info",
}
PNG = encode_image(np.full((32, 32, 3), 128, np.uint8))


def log_records(server: ServerProcess) -> list[dict[str, Any]]:
    """Every complete line of the server's log, each of which must be one JSON object (a line
    still being written, with no newline yet, is left for the next read)."""
    text = server.log_path.read_text()
    lines = [line for line in text[: text.rfind("\n") + 1].splitlines() if line.strip()]
    return [json.loads(line) for line in lines]


def wait_for(predicate: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.05)


@pytest.fixture(scope="module")
def json_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    env = {**BASE_ENV, "VLV_LOG_FORMAT": "json", "VLV_API_KEYS": KEY}
    with spawn_server(tmp_path_factory.mktemp("json-logs"), env) as srv:
        yield srv


def test_json_log_lines_carry_the_request_id_of_the_response(json_server: ServerProcess) -> None:
    url, headers = json_server.url, {"Authorization": f"Bearer {KEY}"}
    given = httpx.post(
        f"{url}/v1/sessions",
        json={"category": "bed"},
        headers={**headers, "X-Request-ID": "e2e-given.1"},
    )
    assert given.status_code == 201 and given.headers["x-request-id"] == "e2e-given.1"
    sid = given.json()["session_id"]
    made = httpx.get(f"{url}/v1/sessions/{sid}", headers=headers)
    assert made.status_code == 200
    generated = made.headers["x-request-id"]
    assert re.fullmatch(r"[0-9a-f]{32}", generated)
    denied = httpx.get(f"{url}/v1/sessions/{sid}")
    assert denied.status_code == 401
    expected = [
        ("e2e-given.1", "POST", "/v1/sessions", 201),
        (generated, "GET", "/v1/sessions/{session_id}", 200),
        (denied.headers["x-request-id"], "GET", "unmatched", 401),
    ]

    def access_lines() -> dict[str, dict[str, Any]]:
        return {
            r["request_id"]: r
            for r in log_records(json_server)
            if r["logger"] == "service.access" and "request_id" in r
        }

    # Wait for these three requests' own lines: the server logs other requests too (the
    # fixture's readiness probes), and a line is written after its response is sent.
    wanted = {request_id for request_id, *_ in expected}
    wait_for(lambda: wanted <= access_lines().keys(), 10.0, "the three requests' access lines")
    lines = access_lines()
    for request_id, method, route, status in expected:
        line = lines[request_id]
        assert (line["method"], line["route"], line["status"]) == (method, route, status), line
        assert line["level"] == "info" and line["duration_ms"] >= 0 and line["ts"]
    records = log_records(json_server)
    assert any(r["logger"].startswith("uvicorn") for r in records)  # uvicorn's own lines too
    text = json_server.log_path.read_text()
    assert KEY not in text and sid not in text  # neither the key nor a session id is logged


def test_sigterm_lets_the_in_flight_request_finish_then_exits_0(tmp_path: Path) -> None:
    # A lone image waits max_wait_ms (1 s) for a batch to fill: a request that is in flight for
    # a known while, visible as vlv_batch_queue_depth 1.
    env = {**BASE_ENV, "VLV_MAX_WAIT_MS": "1000", "VLV_SHUTDOWN_GRACE_S": "10"}
    server = spawn_server(tmp_path, env)
    try:
        result: dict[str, Any] = {}

        def call() -> None:
            try:
                result["response"] = httpx.post(
                    f"{server.url}/v1/value", json={"images": [PNG]}, timeout=30
                )
            except httpx.HTTPError as exc:
                result["error"] = exc

        worker = threading.Thread(target=call)
        worker.start()
        wait_for(
            lambda: "vlv_batch_queue_depth 1.0" in httpx.get(f"{server.url}/metrics").text,
            10.0,
            "the request to be queued",
        )
        server.process.send_signal(signal.SIGTERM)
        address = urlsplit(server.url)
        wait_for(lambda: refused(address.hostname, address.port), 5.0, "new connections refused")
        worker.join(timeout=20)
        assert not worker.is_alive()
        assert "error" not in result, result
        response = result["response"]
        assert response.status_code == 200, response.text
        body = response.json()
        assert len(body["values"]) == 1 and len(body["values"][0]) == 5
        assert server.process.wait(timeout=15) == 0, server.log()
    finally:
        server.stop()


def refused(host: str | None, port: int | None) -> bool:
    try:
        with socket.create_connection((host or "127.0.0.1", port or 0), timeout=0.5):
            return False
    except ConnectionRefusedError:
        return True


def start_up(**env: str) -> subprocess.CompletedProcess[str]:
    """`python -m service` with these VLV_* variables, to the end (it is meant to refuse)."""
    return subprocess.run(
        [sys.executable, "-m", "service", "--port", "0"],
        env={**os.environ, **BASE_ENV, **env},
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_an_empty_key_file_stops_the_server_at_startup(tmp_path: Path) -> None:
    keys = tmp_path / "keys.txt"
    keys.write_text("# no keys yet\n\n")
    done = start_up(VLV_API_KEYS_FILE=str(keys))
    assert done.returncode == 1
    assert "holds no key" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.parametrize(
    ("variable", "value", "why"),
    [
        ("VLV_MAX_SESSIONS", "abc", "valid integer"),
        ("VLV_MAX_SESSIONS", "0", "greater than or equal to 1"),
        ("VLV_SESSION_TTL_S", "-1", "greater than 0"),
        ("VLV_RUNTIME", "gpu", "'auto', 'torch'"),
        ("VLV_UNTRAINED_INPUT_SIZE", "8", "greater than or equal to 32"),
    ],
)
def test_an_unusable_setting_is_one_line_naming_it(
    variable: str, value: str, why: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    from service.__main__ import main

    monkeypatch.setenv(variable, value)
    with pytest.raises(SystemExit) as done:
        main(["--port", "0"])
    message = str(done.value.code)
    assert message.startswith(f"python -m service: {variable}={value!r}: "), message
    assert why in message and "\n" not in message


def test_unusable_settings_stop_the_server_at_startup_without_a_traceback() -> None:
    done = start_up(VLV_MAX_SESSIONS="many", VLV_RUNTIME="gpu")
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert "VLV_MAX_SESSIONS='many'" in lines[0] and "VLV_RUNTIME='gpu'" in lines[0]


# --- the body limit and the request id on the shared server (the other limits: in-process,
# tests/service/test_bad_session_calls.py) ----------------------------------------------------


def test_the_body_limits_413_echoes_the_request_id(
    base_url: str, server_env: dict[str, str]
) -> None:
    limit = int(server_env["VLV_MAX_BODY_BYTES"])
    r = httpx.post(
        f"{base_url}/v1/plan", content=b"x" * (limit + 1), headers={"X-Request-ID": "big-1"}
    )
    assert r.status_code == 413 and r.json()["error"]["code"] == "PAYLOAD_TOO_LARGE"
    assert r.headers["x-request-id"] == "big-1"


def test_the_client_sends_its_api_key(
    json_server: ServerProcess, monkeypatch: pytest.MonkeyPatch
) -> None:
    from client import ApiError, Client

    monkeypatch.delenv("VLV_API_KEY", raising=False)
    with Client(json_server.url) as anonymous, pytest.raises(ApiError) as info:
        anonymous.create_session("chair")
    assert (info.value.status, info.value.code) == (401, "UNAUTHORIZED")
    with Client(json_server.url, api_key=KEY) as keyed:
        sid = keyed.create_session("chair")
        keyed.delete_session(sid)
    # The environment variable is the default, as the sim runner's workers use it.
    monkeypatch.setenv("VLV_API_KEY", KEY)
    with Client(json_server.url) as from_env:
        from_env.delete_session(from_env.create_session("bed"))
