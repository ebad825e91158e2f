"""Slow clients against a real ``python -m service`` on 127.0.0.1, over raw sockets.

Clients that dribble their head or body, send nothing, send a huge head, or open more
connections than the server takes are answered (408 / 400 / 503) and cut off within the stated
bounds, while clients that are merely slow within them, or idle between keep-alive requests,
are served. The bounds are set small here so each case takes about a second.
"""

from __future__ import annotations

import base64
import contextlib
import json
import socket
import time
from collections.abc import Iterator

import cv2
import numpy as np
import pytest

from sim_runner.launcher import ServerProcess, spawn_server

pytestmark = pytest.mark.e2e

HEAD_S = 1.0
BODY_S = 1.5
MAX_CONNECTIONS = 6
MARGIN_S = 1.5  # scheduling slack on a loaded 2-core machine

ENV = {
    "VLV_UNTRAINED": "1",
    "VLV_UNTRAINED_INPUT_SIZE": "32",
    "VLV_TORCH_THREADS": "1",
    "VLV_LOG_LEVEL": "warning",
    "VLV_HEADER_TIMEOUT_S": str(HEAD_S),
    "VLV_BODY_TIMEOUT_S": str(BODY_S),
    "VLV_MAX_CONNECTIONS": str(MAX_CONNECTIONS),
    "VLV_MAX_HEADER_BYTES": "4096",
}

PLAN = json.dumps(
    {
        "map": {
            "encoding": "png",
            "data": base64.b64encode(
                cv2.imencode(".png", np.zeros((20, 20), np.uint8))[1]
            ).decode(),
            "resolution_m": 0.1,
            "origin_xy": [0, 0],
        },
        "start": {"x": 0.25, "y": 0.25, "heading_rad": 0.0},
        "goal_xy": [1.55, 1.55],
    }
).encode()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    with spawn_server(tmp_path_factory.mktemp("slow"), ENV) as srv:
        yield srv


@pytest.fixture()
def port(server: ServerProcess) -> int:
    wait_for_free_slots(server)
    return int(server.url.rsplit(":", 1)[1])


def wait_for_free_slots(server: ServerProcess) -> None:
    """Until every connection slot is free again (earlier cases' connections are closed by the
    server within the head deadline): polled with MAX_CONNECTIONS requests at once, each
    answered 200 only while the server holds no more than MAX_CONNECTIONS connections."""
    port = int(server.url.rsplit(":", 1)[1])
    deadline = time.monotonic() + HEAD_S + BODY_S + MARGIN_S + 10
    while True:
        socks = [connect(port) for _ in range(MAX_CONNECTIONS)]
        try:
            for sock in socks:
                sock.sendall(
                    b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"
                )
            statuses = [read_response(sock)[0] for sock in socks]
            for sock in socks:  # the server closes each after its answer
                assert closed_by_server(sock)
        finally:
            for sock in socks:
                sock.close()
        if statuses == [200] * MAX_CONNECTIONS:
            return
        assert time.monotonic() < deadline, f"connection slots still taken: {statuses}"
        time.sleep(0.05)


def connect(port: int) -> socket.socket:
    return socket.create_connection(("127.0.0.1", port), timeout=HEAD_S + BODY_S + 10)


def read_response(sock: socket.socket) -> tuple[int, dict[str, str], bytes]:
    """One whole response (status, headers, body); raises if the connection ends first."""
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = sock.recv(65536)
        if not chunk:
            raise ConnectionError(f"connection closed before a response: {data!r}")
        data += chunk
    head, body = data.split(b"\r\n\r\n", 1)
    lines = head.decode("latin-1").split("\r\n")
    headers = {k.lower(): v.strip() for k, v in (line.split(":", 1) for line in lines[1:])}
    while len(body) < int(headers.get("content-length", "0")):
        chunk = sock.recv(65536)
        if not chunk:
            raise ConnectionError("connection closed mid-body")
        body += chunk
    return int(lines[0].split()[1]), headers, body


def closed_by_server(sock: socket.socket) -> bool:
    """True when the server has closed its side (EOF or reset)."""
    try:
        return sock.recv(1) == b""
    except ConnectionResetError:
        return True


def post_plan_head(length: int) -> bytes:
    return (
        "POST /v1/plan HTTP/1.1\r\nHost: 127.0.0.1\r\ncontent-type: application/json\r\n"
        f"content-length: {length}\r\n\r\n"
    ).encode()


def get(path: str) -> bytes:
    return f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n".encode()


def assert_envelope(body: bytes, code: str) -> None:
    assert json.loads(body)["error"]["code"] == code, body


def assert_cut_off_with_408(sock: socket.socket) -> None:
    """The server answered 408 REQUEST_TIMEOUT with the envelope and closed the connection."""
    status, headers, body = read_response(sock)
    assert status == 408
    assert headers["connection"] == "close"
    assert_envelope(body, "REQUEST_TIMEOUT")
    assert closed_by_server(sock)


def healthz_answers(port: int) -> bool:
    with connect(port) as sock:
        sock.sendall(get("/healthz"))
        return read_response(sock)[0] == 200


@pytest.mark.parametrize("gap_s", [0.1, 0.3])
def test_a_head_dribbled_byte_by_byte_is_cut_off_with_a_408(port: int, gap_s: float) -> None:
    request = get("/healthz")
    with connect(port) as sock:
        t0 = time.monotonic()
        for byte in request[:-4]:
            try:
                sock.sendall(bytes([byte]))
            except (BrokenPipeError, ConnectionResetError):
                break
            if time.monotonic() - t0 > HEAD_S + MARGIN_S:
                break
            time.sleep(gap_s)
        assert_cut_off_with_408(sock)
        assert time.monotonic() - t0 < HEAD_S + MARGIN_S
    assert healthz_answers(port)


def test_a_connection_that_sends_nothing_is_closed_after_the_head_deadline(port: int) -> None:
    with connect(port) as sock:
        t0 = time.monotonic()
        assert_cut_off_with_408(sock)
        assert HEAD_S - 0.2 < time.monotonic() - t0 < HEAD_S + MARGIN_S


@pytest.mark.parametrize("sent", [0, 1, len(PLAN) - 1])
def test_a_body_that_does_not_arrive_in_time_gets_a_408_and_a_closed_connection(
    port: int, sent: int
) -> None:
    with connect(port) as sock:
        sock.sendall(post_plan_head(len(PLAN)))
        t0 = time.monotonic()
        for byte in PLAN[:sent]:
            sock.sendall(bytes([byte]))
            if time.monotonic() - t0 > BODY_S / 2:
                break
            time.sleep(0.05)
        assert_cut_off_with_408(sock)
        assert time.monotonic() - t0 < BODY_S + MARGIN_S
    assert healthz_answers(port)


def test_a_body_slow_but_within_the_deadline_is_served(port: int) -> None:
    with connect(port) as sock:
        sock.sendall(post_plan_head(len(PLAN)))
        third = len(PLAN) // 3
        for part in (PLAN[:third], PLAN[third : 2 * third], PLAN[2 * third :]):
            time.sleep(BODY_S / 5)
            sock.sendall(part)
        status, _, body = read_response(sock)
        assert status == 200, body
        assert json.loads(body)["distance_m"] > 1.0


def test_a_keep_alive_connection_idle_past_the_head_deadline_still_serves(port: int) -> None:
    with connect(port) as sock:
        sock.sendall(get("/healthz"))
        assert read_response(sock)[0] == 200
        time.sleep(HEAD_S + 0.5)  # idle between requests: the keep-alive bound, not the head's
        sock.sendall(get("/healthz"))
        assert read_response(sock)[0] == 200


def test_heads_at_the_cap_are_served_in_one_piece_or_in_two(port: int) -> None:
    head = get("/healthz")
    padded = head[:-2] + b"x-pad: " + b"a" * (4096 - len(head) - 9) + b"\r\n\r\n"
    assert len(padded) == 4096
    with connect(port) as sock:
        sock.sendall(padded)
        assert read_response(sock)[0] == 200
        sock.sendall(padded[:-2])  # the terminator split across two reads
        time.sleep(0.1)
        sock.sendall(padded[-2:])
        assert read_response(sock)[0] == 200
        sock.sendall(padded[:-2] + b"a\r\n\r\n")  # one byte over
        assert read_response(sock)[0] == 431


@pytest.mark.parametrize("header_bytes", [4100, 50_000, 1_000_000])
def test_an_oversized_head_gets_a_431_and_a_closed_connection(port: int, header_bytes: int) -> None:
    with connect(port) as sock:
        head = f"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nx-pad: {'a' * header_bytes}\r\n\r\n"
        # The server may close while the rest is still being sent.
        with contextlib.suppress(BrokenPipeError, ConnectionResetError):
            sock.sendall(head.encode())
        status, _, body = read_response(sock)
        assert status == 431
        assert_envelope(body, "HEADERS_TOO_LARGE")
        assert closed_by_server(sock)
    assert healthz_answers(port)


def test_connections_over_the_cap_get_503_overloaded_until_slots_free(port: int) -> None:
    held = [connect(port) for _ in range(MAX_CONNECTIONS)]
    try:
        time.sleep(0.2)  # the server has accepted them all
        with connect(port) as extra:
            extra.sendall(get("/healthz"))
            status, headers, body = read_response(extra)
            assert status == 503
            assert headers["retry-after"] == "1"
            assert headers["connection"] == "close"
            assert_envelope(body, "OVERLOADED")
            assert closed_by_server(extra)
        # The held connections send nothing: the head deadline frees their slots.
        for sock in held:  # each read waits for its 408 (the socket's timeout bounds it)
            assert_cut_off_with_408(sock)
    finally:
        for sock in held:
            sock.close()
    assert healthz_answers(port)
