"""What both HTTP clients do around each exchange: the retries of a 503 that says when to, the
call's deadline (``X-Request-Timeout``, and the client's own timeouts cut to it), and httpx's
failures turned into :class:`~client.errors.TransportError`.
"""

from __future__ import annotations

import random
import time
from typing import Any

import httpx

from client.errors import TransportError

#: 503 answers with Retry-After (OVERLOADED, SESSION_STORE_UNAVAILABLE) are retried this many
#: times, after the server's Retry-After (at most MAX_RETRY_WAIT_S) with up to 50% jitter.
DEFAULT_RETRIES = 3
MAX_RETRY_WAIT_S = 10.0
#: The header that gives a request its deadline, in seconds; the server takes (0, 600].
TIMEOUT_HEADER = "X-Request-Timeout"
MAX_DEADLINE_S = 600.0
#: With a deadline, the client waits this much longer than it for the server's own answer
#: (503 DEADLINE_EXCEEDED) before it gives up itself (TransportError TIMEOUT).
DEADLINE_MARGIN_S = 1.0


def retry_wait(response: httpx.Response, attempt: int, retries: int) -> float | None:
    """Seconds to wait before retrying a 503 with Retry-After (at most MAX_RETRY_WAIT_S, plus
    up to 50% jitter), or None to give up."""
    after = response.headers.get("retry-after")
    if response.status_code != 503 or after is None or attempt >= retries:
        return None
    try:
        seconds = min(max(float(after), 0.0), MAX_RETRY_WAIT_S)
    except ValueError:
        return None
    return seconds * (1.0 + 0.5 * random.random())


def checked_deadline(deadline_s: float | None) -> float | None:
    """deadline_s, or None; ValueError unless it is seconds in (0, MAX_DEADLINE_S]."""
    if deadline_s is None:
        return None
    seconds = float(deadline_s)
    if not 0.0 < seconds <= MAX_DEADLINE_S:
        raise ValueError(f"deadline_s must be seconds in (0, {MAX_DEADLINE_S:g}], got {deadline_s}")
    return seconds


def _cut(timeout: httpx.Timeout, limit: float) -> httpx.Timeout:
    """timeout with each of its parts at most limit seconds (None, no limit, becomes limit)."""
    parts = (timeout.connect, timeout.read, timeout.write, timeout.pool)
    connect, read, write, pool = (limit if p is None else min(p, limit) for p in parts)
    return httpx.Timeout(connect=connect, read=read, write=write, pool=pool)


class Attempts:
    """One call's attempts: the options of each request (its deadline header and timeouts)
    and, after each answer, whether and how long to wait before the next."""

    def __init__(self, retries: int, deadline_s: float | None, timeout: httpx.Timeout) -> None:
        self._retries = retries
        self._attempt = 0
        self._timeout = timeout
        self._ends = None if deadline_s is None else time.monotonic() + deadline_s

    def options(self) -> dict[str, Any]:
        """httpx request arguments: none without a deadline; with one, the time left as
        ``X-Request-Timeout`` and the timeouts cut to it (plus DEADLINE_MARGIN_S)."""
        if self._ends is None:
            return {}
        left = max(self._ends - time.monotonic(), 0.001)
        return {
            "headers": {TIMEOUT_HEADER: f"{left:.3f}"},
            "timeout": _cut(self._timeout, left + DEADLINE_MARGIN_S),
        }

    def wait_before_retry(self, response: httpx.Response) -> float | None:
        """Seconds to wait before trying again, or None to give this answer to the caller (no
        retry asked for, retries spent, or the wait would pass the deadline)."""
        wait = retry_wait(response, self._attempt, self._retries)
        self._attempt += 1
        if wait is not None and self._ends is not None and time.monotonic() + wait >= self._ends:
            return None
        return wait


def transport_error(exc: httpx.HTTPError, method: str, url: str) -> TransportError:
    """The TransportError for an httpx failure of the request ``method url``."""
    if isinstance(exc, (httpx.ConnectError, httpx.ConnectTimeout, httpx.UnsupportedProtocol)):
        code, what = "UNREACHABLE", "the server cannot be reached"
    elif isinstance(exc, httpx.ProxyError):
        code, what = "UNREACHABLE", "the proxy failed"
    elif isinstance(exc, httpx.TimeoutException):
        code, what = "TIMEOUT", "no answer in time"
    else:
        code, what = "CONNECTION_LOST", "the connection failed before a whole answer came"
    detail = str(exc) or type(exc).__name__
    return TransportError(code, f"{method} {url}: {what} ({detail})", method, url)


def json_answer(response: httpx.Response) -> Any:
    """The JSON of a 2xx answer (None if empty); TransportError INVALID_ANSWER if it is not JSON."""
    if not response.content:
        return None
    try:
        return response.json()
    except ValueError as exc:
        request = response.request
        message = (
            f"{request.method} {request.url}: a {response.status_code} answer that is not JSON"
        )
        raise TransportError("INVALID_ANSWER", message, request.method, str(request.url)) from exc
