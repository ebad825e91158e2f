"""Errors that carry an API error code: what the server's error envelope holds.

``CodedError`` is the shape every such error has (an UPPER_SNAKE ``code``, a ``message``,
``details``), on both sides of the wire: the client's ``ApiError`` for a non-2xx answer, its
``WireError`` for a payload that does not decode, and the server's planning and policy errors,
which the server turns into the envelope. No imports beyond the standard library.

What a call of ``Client`` or ``AsyncClient`` raises when it gets no usable answer is a
``ClientError``: ``ApiError`` (the server answered, with an error) or ``TransportError`` (no
answer: the server cannot be reached, the call ran out of time, or the connection broke).
"""

from __future__ import annotations

from typing import Any


class CodedError(Exception):
    """An error with an UPPER_SNAKE API code, a message and JSON-able details."""

    def __init__(self, code: str, message: str, details: Any = None) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.details = details


class ClientError(CodedError):
    """A client call got no usable answer: ``ApiError`` or ``TransportError``."""


class ApiError(ClientError):
    """A non-2xx answer: HTTP status, UPPER_SNAKE code (docs/http-api.md), message and details."""

    def __init__(self, status: int, code: str, message: str, details: Any = None) -> None:
        super().__init__(code, message, details)
        self.args = (f"{status} {code}: {message}",)
        self.status = status

    @classmethod
    def from_response(cls, status: int, body: Any, text: str = "") -> ApiError:
        """Build from a response body; tolerates bodies that are not the envelope."""
        if isinstance(body, dict) and isinstance(body.get("error"), dict):
            err = body["error"]
            return cls(
                status,
                str(err.get("code", f"HTTP_{status}")),
                str(err.get("message", "")),
                err.get("details"),
            )
        return cls(status, f"HTTP_{status}", text[:500] or "no error envelope in the response")


#: TransportError codes, and what each means for the request.
TRANSPORT_CODES = {
    # Nothing was sent: the call may be repeated as it is.
    "UNREACHABLE": "no connection: refused, no route, a name that does not resolve, a bad URL",
    # The request may have been served: a session step may have been taken.
    "TIMEOUT": "no answer in time (the client's timeout, or the call's deadline)",
    "CONNECTION_LOST": "the connection broke or closed before a whole answer came",
    "INVALID_ANSWER": "a 2xx answer that is not JSON (another program on that port?)",
}


class TransportError(ClientError):
    """No answer from the server. ``code`` is one of ``TRANSPORT_CODES``; ``method`` and
    ``url`` name the request; the underlying exception (httpx's) is ``__cause__``."""

    def __init__(self, code: str, message: str, method: str, url: str) -> None:
        super().__init__(code, message, {"method": method, "url": url})
        self.args = (f"{code}: {message}",)
        self.method = method
        self.url = url
