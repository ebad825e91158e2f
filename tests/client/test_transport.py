"""What the clients raise when no answer comes, and how a call's deadline goes out.

Real sockets on loopback stand in for the network's failures: a port nobody listens on, a
name that does not resolve, a server that accepts and says nothing, one that hangs up, one
that answers something other than JSON. Each must come out of both clients as one
``TransportError`` (a ``ClientError``) with httpx's exception as its cause, and ``ready()``
must answer False instead of raising.
"""

from __future__ import annotations

import asyncio
import re
import socket
import threading
import time
from collections.abc import Callable, Iterator

import httpx
import pytest

from client import ApiError, AsyncClient, Client, ClientError, TransportError
from client._transport import DEADLINE_MARGIN_S, TIMEOUT_HEADER

PNG = "iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAIAAACQd1PeAAAADElEQVR4nGNgYGAAAAAEAAH2FzhVAAAAAElFTkSuQmCC"


def closed_port() -> int:
    """A loopback port that refuses connections (bound, then closed, nobody listening)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Loopback:
    """A TCP server on 127.0.0.1 whose every connection gets ``reply(conn)`` on a thread."""

    def __init__(self, reply: Callable[[socket.socket], None]) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}"
        self.conns: list[socket.socket] = []
        self._reply = reply
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(conn)
            threading.Thread(target=self._reply, args=(conn,), daemon=True).start()

    def close(self) -> None:
        self.sock.close()
        for conn in self.conns:
            conn.close()


def _read_head(conn: socket.socket) -> bool:
    """Reads one request's head (and what came with it); False if the client closed."""
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = conn.recv(65536)
        if not chunk:
            return False
        data += chunk
    return True


def silent(conn: socket.socket) -> None:
    """Reads the request and never answers (the connection stays open)."""
    _read_head(conn)


def _read_request(conn: socket.socket) -> None:
    """Reads one whole request, head and body (by its Content-Length)."""
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = conn.recv(65536)
        if not chunk:
            return
        data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    found = re.search(rb"(?im)^content-length:\s*(\d+)", head)
    missing = (int(found.group(1)) if found else 0) - len(body)
    while missing > 0:
        chunk = conn.recv(65536)
        if not chunk:
            return
        missing -= len(chunk)


def hangs_up(conn: socket.socket) -> None:
    """Reads the whole request, then closes the connection without a word. Reading the body
    first matters: a socket closed with unread bytes sends a reset, not an end, and the client
    would see a reset (ReadError) or an end (RemoteProtocolError) by the timing."""
    _read_request(conn)
    conn.close()


def html(conn: socket.socket) -> None:
    """Answers every request 200 with an HTML page, as another program on the port would
    (the request's body is small enough to come with its head, and is ignored)."""
    body = b"<html><body>router login</body></html>"
    head = f"HTTP/1.1 200 OK\r\nContent-Type: text/html\r\nContent-Length: {len(body)}\r\n\r\n"
    while _read_head(conn):
        conn.sendall(head.encode() + body)


@pytest.fixture
def loopback() -> Iterator[Callable[[Callable[[socket.socket], None]], Loopback]]:
    servers: list[Loopback] = []

    def start(reply: Callable[[socket.socket], None]) -> Loopback:
        servers.append(Loopback(reply))
        return servers[-1]

    yield start
    for server in servers:
        server.close()


def sync_failure(url: str, **client_options) -> TransportError:
    with Client(url, **client_options) as c:
        assert c.ready() is False
        with pytest.raises(TransportError) as err:
            c.value([PNG])
    return err.value


def async_failure(url: str, **client_options) -> TransportError:
    async def run() -> TransportError:
        async with AsyncClient(url, **client_options) as c:
            assert await c.ready() is False
            with pytest.raises(TransportError) as err:
                await c.value([PNG])
        return err.value

    return asyncio.run(run())


@pytest.fixture(params=[sync_failure, async_failure], ids=["sync", "async"])
def failure(request) -> Callable[..., TransportError]:
    return request.param


def _is_transport_error(err: TransportError, code: str, cause: type[Exception]) -> None:
    assert isinstance(err, ClientError) and not isinstance(err, ApiError)
    assert err.code == code, err
    assert isinstance(err.__cause__, cause), repr(err.__cause__)
    assert err.method == "POST" and err.url.endswith("/v1/value")
    assert err.details == {"method": "POST", "url": err.url}
    assert code in str(err) and err.url in str(err)


def test_a_refused_connection_is_unreachable(failure) -> None:
    url = f"http://127.0.0.1:{closed_port()}"
    _is_transport_error(failure(url), "UNREACHABLE", httpx.ConnectError)


def test_a_name_that_does_not_resolve_is_unreachable(failure) -> None:
    # .invalid never resolves (RFC 6761).
    err = failure("http://vlv-server.invalid:8000", timeout=5.0)
    _is_transport_error(err, "UNREACHABLE", httpx.ConnectError)


def test_a_server_that_says_nothing_is_a_timeout(failure, loopback) -> None:
    server = loopback(silent)
    _is_transport_error(failure(server.url, timeout=0.3), "TIMEOUT", httpx.ReadTimeout)


def test_a_server_that_hangs_up_is_a_lost_connection(failure, loopback) -> None:
    server = loopback(hangs_up)
    err = failure(server.url, retries=0)
    _is_transport_error(err, "CONNECTION_LOST", httpx.RemoteProtocolError)


def test_an_answer_that_is_not_json_is_an_invalid_answer(failure, loopback) -> None:
    server = loopback(html)
    err = failure(server.url)
    assert err.code == "INVALID_ANSWER" and isinstance(err.__cause__, ValueError)
    assert err.url == f"{server.url}/v1/value"


def test_health_raises_where_ready_answers_false() -> None:
    with Client(f"http://127.0.0.1:{closed_port()}") as c:
        assert c.ready() is False
        with pytest.raises(TransportError):
            c.health()


# ---- deadlines -------------------------------------------------------------------------------


def recording(status: int = 200, headers: dict | None = None) -> tuple[httpx.MockTransport, list]:
    """A transport that answers every request alike and keeps the requests."""
    seen: list[httpx.Request] = []

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request)
        if status == 200:
            return httpx.Response(200, json={"status": "ok"})
        error = {"code": "OVERLOADED", "message": "full", "details": None}
        return httpx.Response(status, json={"error": error}, headers=headers or {})

    return httpx.MockTransport(handler), seen


def test_the_deadline_goes_out_as_x_request_timeout() -> None:
    transport, seen = recording()
    with Client("http://robot.test", transport=transport) as c:
        c.health()
    with Client("http://robot.test", transport=transport, deadline_s=2.5) as c:
        c.health()
        c._post("/v1/value", {"images": [PNG]}, deadline_s=0.75)  # a call's own wins
    assert TIMEOUT_HEADER.lower() not in seen[0].headers
    client_wide, own = (float(r.headers[TIMEOUT_HEADER]) for r in seen[1:])
    assert 2.4 < client_wide <= 2.5 and 0.65 < own <= 0.75
    # The client waits for the server's answer up to the deadline and its margin, no more.
    assert seen[2].extensions["timeout"]["read"] == pytest.approx(own + DEADLINE_MARGIN_S, 0.1)


def test_the_async_client_sends_it_too() -> None:
    seen: list[httpx.Request] = []

    async def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request)
        return httpx.Response(200, json={"status": "ok"})

    async def run() -> None:
        transport = httpx.MockTransport(handler)
        async with AsyncClient("http://robot.test", transport=transport, deadline_s=4) as c:
            await c.health()

    asyncio.run(run())
    assert 3.9 < float(seen[0].headers[TIMEOUT_HEADER]) <= 4.0


@pytest.mark.parametrize("bad", [0, -1, 601, float("nan")])
def test_a_deadline_the_server_would_refuse_is_a_value_error(bad: float) -> None:
    with pytest.raises(ValueError, match="deadline_s"):
        Client("http://robot.test", deadline_s=bad)
    with (
        Client("http://robot.test", transport=recording()[0]) as c,
        pytest.raises(ValueError, match="deadline_s"),
    ):
        c.value([PNG], deadline_s=bad)


def test_retries_stop_at_the_deadline() -> None:
    transport, seen = recording(503, {"Retry-After": "1"})
    t0 = time.monotonic()
    with (
        Client("http://robot.test", transport=transport, deadline_s=0.5) as c,
        pytest.raises(ApiError) as err,
    ):
        c.health()
    assert err.value.code == "OVERLOADED" and len(seen) == 1  # a 1 s wait would pass 0.5 s
    assert time.monotonic() - t0 < 0.5


def test_the_deadline_bounds_the_wait_for_a_silent_server(loopback) -> None:
    server = loopback(silent)
    t0 = time.monotonic()
    # The client's own read timeout is 30 s.
    with Client(server.url, deadline_s=0.3) as c, pytest.raises(TransportError) as err:
        c.value([PNG])
    took = time.monotonic() - t0
    assert err.value.code == "TIMEOUT"
    assert 0.3 <= took < 0.3 + DEADLINE_MARGIN_S + 2.0, took
