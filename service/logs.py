"""Logging: text or JSON lines, a request id on every record and response, one access line each.

- :func:`configure_logging` sets up the root logger once for the process (``python -m service``
  calls it; uvicorn is then told not to install its own config, so its loggers, ``uvicorn`` and
  ``uvicorn.error``, go through the same handler). ``VLV_LOG_FORMAT=json`` writes one JSON
  object per line: ``ts`` (UTC, ISO 8601), ``level``, ``logger``, ``message``, ``request_id``
  when the record was logged while serving a request, ``exc_info`` (the traceback text) when
  there is one, and any ``extra=`` fields (the access line's ``method``, ``route``, ``status``,
  ``duration_ms``).
- :class:`RequestContext` (the outermost middleware) gives each request an id: the client's
  ``X-Request-ID`` (``VLV_REQUEST_ID_HEADER``) when it is a sane token (1-128 characters of
  ``[A-Za-z0-9._-]``), else a fresh ``uuid4().hex``. The id sits in a contextvar that every log
  record picks up (``asyncio.to_thread`` copies it into worker threads), and is echoed in the
  response header of every response: errors, 401s and the body limit's 413s included, and the
  500 of an unexpected exception, which this middleware sends itself since Starlette's
  error middleware answers outside every user middleware.
- It also writes the access line (logger ``service.access``, info): method, route *template*
  (``/v1/sessions/{session_id}``, never the raw path: session ids are credentials when keys are
  off, and templates keep the log greppable), status, milliseconds. uvicorn's own access log,
  which prints raw paths, is turned off.
"""

from __future__ import annotations

import contextvars
import json
import logging
import re
import sys
import time
import uuid
from datetime import UTC, datetime
from typing import Any

from starlette.datastructures import MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.config import Settings
from service.errors import error_response

#: The id of the request being served in this context; None outside requests.
REQUEST_ID: contextvars.ContextVar[str | None] = contextvars.ContextVar("request_id", default=None)

_SANE_ID = re.compile(r"[A-Za-z0-9._-]{1,128}")
TEXT_FORMAT = "%(asctime)s %(levelname)s %(name)s [%(request_id)s]: %(message)s"

access_log = logging.getLogger("service.access")

# Attributes every LogRecord has; anything else on a record came from ``extra=``.
_RECORD_ATTRS = frozenset(logging.makeLogRecord({}).__dict__) | {"message", "asctime"}
_SKIPPED_EXTRAS = frozenset({"request_id", "color_message"})  # ours; uvicorn's coloured copy


def current_request_id() -> str | None:
    """The id of the request this code runs for, if any."""
    return REQUEST_ID.get()


def sane_request_id(value: str | None) -> str | None:
    """``value`` if it is a usable request id (1-128 of ``[A-Za-z0-9._-]``), else None."""
    if value is not None and _SANE_ID.fullmatch(value):
        return value
    return None


class RequestIdFilter(logging.Filter):
    """Put ``request_id`` (the contextvar's, or None) on every record that passes a handler."""

    def filter(self, record: logging.LogRecord) -> bool:
        if not hasattr(record, "request_id"):
            record.request_id = REQUEST_ID.get()
        return True


class JsonFormatter(logging.Formatter):
    """One JSON object per record, on one line."""

    def format(self, record: logging.LogRecord) -> str:
        out: dict[str, Any] = {
            "ts": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds"),
            "level": record.levelname.lower(),
            "logger": record.name,
            "message": record.getMessage(),
        }
        request_id = getattr(record, "request_id", None)
        if request_id is not None:
            out["request_id"] = request_id
        for key, value in record.__dict__.items():
            if key not in _RECORD_ATTRS and key not in _SKIPPED_EXTRAS and key not in out:
                out[key] = value
        if record.exc_info:
            out["exc_info"] = self.formatException(record.exc_info)
        if record.stack_info:
            out["stack_info"] = self.formatStack(record.stack_info)
        return json.dumps(out, default=str, ensure_ascii=False)


class _TextFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        if getattr(record, "request_id", None) is None:
            record.request_id = "-"
            try:
                return super().format(record)
            finally:
                record.request_id = None
        return super().format(record)


def configure_logging(settings: Settings) -> None:
    """Send every logger's records to stderr, as text or JSON lines, at ``settings.log_level``."""
    handler = logging.StreamHandler(sys.stderr)
    handler.addFilter(RequestIdFilter())
    if settings.log_format == "json":
        handler.setFormatter(JsonFormatter())
    else:
        handler.setFormatter(_TextFormatter(TEXT_FORMAT))
    root = logging.getLogger()
    for old in list(root.handlers):
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(settings.log_level.upper())
    logging.captureWarnings(True)  # warnings become records too (logger py.warnings)
    for name in ("uvicorn", "uvicorn.error", "uvicorn.access", "uvicorn.asgi"):
        uvicorn_logger = logging.getLogger(name)
        uvicorn_logger.handlers.clear()
        uvicorn_logger.propagate = True


class RequestContext:
    """ASGI middleware, outermost: request id (contextvar + response header) and access line."""

    def __init__(self, app: ASGIApp, header: str = "X-Request-ID") -> None:
        self.app = app
        self.header = header
        self._header_bytes = header.lower().encode("latin-1")

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        given = None
        for name, value in scope.get("headers", ()):
            if name == self._header_bytes:
                given = sane_request_id(value.decode("latin-1"))
                break
        request_id = given or uuid.uuid4().hex
        # Not reset on the way out: each request runs in its own task (uvicorn, TestClient), and
        # what is logged after this returns (the 500 handler, uvicorn's traceback) keeps the id.
        REQUEST_ID.set(request_id)
        t0 = time.perf_counter()
        status = 500
        started = False

        async def send_with_id(message: Message) -> None:
            nonlocal status, started
            if message["type"] == "http.response.start":
                started = True
                status = message["status"]
                MutableHeaders(scope=message)[self.header] = request_id
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        except Exception:
            if not started:
                response = error_response(500, "INTERNAL", "internal server error")
                await response(scope, receive, send_with_id)
            raise
        finally:
            if access_log.isEnabledFor(logging.INFO):
                self._log_access(scope, status, (time.perf_counter() - t0) * 1e3)

    @staticmethod
    def _log_access(scope: Scope, status: int, ms: float) -> None:
        # The router wrote the matched route into the shared scope; unmatched: 404s, 401s.
        route = getattr(scope.get("route"), "path", "unmatched")
        access_log.info(
            "%s %s %d %.1f ms",
            scope["method"],
            route,
            status,
            ms,
            extra={
                "method": scope["method"],
                "route": route,
                "status": status,
                "duration_ms": round(ms, 3),
            },
        )
