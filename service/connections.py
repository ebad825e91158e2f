"""Bounds on client connections that uvicorn does not set itself: :func:`bounded_protocol`.

uvicorn's HTTP/1.1 protocol (h11) arms its idle timer only after a response, so a connection
that opens and never completes a request head (one that sends nothing, or dribbles a byte a
second) is held for ever. The protocol class here, a subclass of uvicorn's, adds:

- **a head deadline** (``VLV_HEADER_TIMEOUT_S``): from the connection's opening, and from the
  first byte of each later request, the request line and headers must arrive within it. Past
  it, the server answers ``408 REQUEST_TIMEOUT`` (the error envelope) and closes the
  connection. A keep-alive connection idle between requests is bounded by ``VLV_KEEP_ALIVE_S``
  as before;
- **a connection cap** (``VLV_MAX_CONNECTIONS``): a connection opened while the cap is reached
  gets ``503 OVERLOADED`` with ``Retry-After`` and ``Connection: close`` for its first request
  (its head is bounded by the deadline above, so such connections do not pile up either);
- **a head size cap** (``VLV_MAX_HEADER_BYTES``): a request line and headers longer than it
  get ``431 HEADERS_TOO_LARGE`` and a closed connection (h11's own bound on what it buffers
  applies only to a head that arrives in pieces).

The body's read time is bounded by :class:`service.middleware.BodyLimits`.
"""

from __future__ import annotations

import asyncio
import json
from typing import Any

from starlette.types import Receive, Scope, Send
from uvicorn.protocols.http.h11_impl import H11Protocol

from service.errors import error_response

#: Seconds a client over the connection cap is told to wait.
RETRY_AFTER_S = 1


def _raw_error(status: int, reason: str, code: str, message: str) -> bytes:
    """A complete error response with the envelope, written before any request was parsed."""
    body = json.dumps({"error": {"code": code, "message": message, "details": None}}).encode()
    head = (
        f"HTTP/1.1 {status} {reason}\r\n"
        "content-type: application/json\r\n"
        f"content-length: {len(body)}\r\n"
        "connection: close\r\n\r\n"
    )
    return head.encode("latin-1") + body


_HEAD_TIMED_OUT = _raw_error(
    408, "Request Timeout", "REQUEST_TIMEOUT", "the request head did not arrive in time"
)


async def _over_capacity(scope: Scope, receive: Receive, send: Send) -> None:
    """The app a connection over the cap is served by: 503, then the connection closes."""
    response = error_response(
        503,
        "OVERLOADED",
        "the server has as many connections open as it takes; retry shortly",
        {"retry_after_s": RETRY_AFTER_S},
    )
    response.headers["Retry-After"] = str(RETRY_AFTER_S)
    response.headers["Connection"] = "close"
    await response(scope, receive, send)


def bounded_protocol(
    header_timeout_s: float, max_connections: int, max_header_bytes: int
) -> type[H11Protocol]:
    """uvicorn's h11 protocol with the head deadline, connection cap and head cap above."""
    head_too_large = _raw_error(
        431,
        "Request Header Fields Too Large",
        "HEADERS_TOO_LARGE",
        f"the request line and headers exceed {max_header_bytes} bytes",
    )

    class BoundedH11Protocol(H11Protocol):
        _head_timer: asyncio.TimerHandle | None = None
        _head_bytes = 0  # of the request head being read
        _head_tail = b""  # its last 3 bytes, to find a terminator split across reads

        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            if len(self.connections) > max_connections:
                self.app = _over_capacity
            self._arm_head_timer()

        def data_received(self, data: bytes) -> None:
            cycle = self.cycle
            if cycle is None or cycle.response_complete:  # reading a request head
                if self._head_timer is None:
                    self._arm_head_timer()  # the first byte of a new request
                if not self._head_fits(data):
                    self._close_with(head_too_large)
                    return
            super().data_received(data)
            if self.cycle is not cycle:  # a request head was parsed: its cycle began
                self._cancel_head_timer()
                self._head_bytes, self._head_tail = 0, b""

        def _head_fits(self, data: bytes) -> bool:
            window = self._head_tail + data
            end = window.find(b"\r\n\r\n")
            in_head = len(data) if end < 0 else end + 4 - len(self._head_tail)
            self._head_bytes += in_head
            self._head_tail = window[-3:]
            return self._head_bytes <= max_header_bytes

        def _close_with(self, response: bytes) -> None:
            self._cancel_head_timer()
            if not self.transport.is_closing():
                self.transport.write(response)
                self.transport.close()

        def connection_lost(self, exc: Exception | None) -> None:
            self._cancel_head_timer()
            super().connection_lost(exc)

        def _arm_head_timer(self) -> None:
            self._cancel_head_timer()
            self._head_timer = self.loop.call_later(header_timeout_s, self._head_timed_out)

        def _cancel_head_timer(self) -> None:
            if self._head_timer is not None:
                self._head_timer.cancel()
                self._head_timer = None

        def _head_timed_out(self) -> None:
            self._head_timer = None
            cycle = self.cycle
            if cycle is not None and not cycle.response_complete:
                return  # a request is being served: its body has its own deadline
            self.logger.info("closing a connection whose request head did not arrive in time")
            self._close_with(_HEAD_TIMED_OUT)

    return BoundedH11Protocol


def protocol_settings(
    header_timeout_s: float, max_connections: int, max_header_bytes: int
) -> dict[str, Any]:
    """The ``uvicorn.Config`` keywords that install these bounds."""
    return {
        "http": bounded_protocol(header_timeout_s, max_connections, max_header_bytes),
        "h11_max_incomplete_event_size": max_header_bytes,
    }
