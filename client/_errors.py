"""Exceptions the client raises for the server's error envelope."""

from __future__ import annotations

from typing import Any


class ApiError(Exception):
    """A non-2xx answer: HTTP status, UPPER_SNAKE code (API.md), message and details."""

    def __init__(self, status: int, code: str, message: str, details: Any = None) -> None:
        super().__init__(f"{status} {code}: {message}")
        self.status = status
        self.code = code
        self.message = message
        self.details = details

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
