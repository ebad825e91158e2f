"""Errors that carry an API error code: what the server's error envelope holds.

``CodedError`` is the shape every such error has (an UPPER_SNAKE ``code``, a ``message``,
``details``), on both sides of the wire: the client's ``ApiError`` for a non-2xx answer, its
``WireError`` for a payload that does not decode, and the server's planning and policy errors,
which the server turns into the envelope. No imports beyond the standard library.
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


class ApiError(CodedError):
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
