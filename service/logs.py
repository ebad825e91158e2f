"""Logging: text or JSON lines, with the id of the request being served on every record.

- :func:`configure_logging` sets up the root logger once for the process (``python -m service``
  calls it; uvicorn is then told not to install its own config, so its loggers, ``uvicorn`` and
  ``uvicorn.error``, go through the same handler). ``VLV_LOG_FORMAT=json`` writes one JSON
  object per line: ``ts`` (UTC, ISO 8601), ``level``, ``logger``, ``message``, ``request_id``
  when the record was logged while serving a request, ``exc_info`` (the traceback text) when
  there is one, and any ``extra=`` fields (the access line's ``method``, ``route``, ``status``,
  ``duration_ms``).
- ``service.middleware.RequestContext`` (the outermost middleware) gives each request an id:
  the client's ``X-Request-ID`` (``VLV_REQUEST_ID_HEADER``) when it is a sane token (1-128
  characters of ``[A-Za-z0-9._-]``), else a fresh ``uuid4().hex``. The id sits in
  :data:`REQUEST_ID`, a contextvar that every log record picks up (``asyncio.to_thread``
  copies it into worker threads), and is echoed in the header of every response: errors, 401s
  and the body limit's 413s included, and the 500 of an unexpected exception.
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
from datetime import datetime, timezone
from typing import Any

from service.config import Settings

#: The id of the request being served in this context; None outside requests.
REQUEST_ID: contextvars.ContextVar[str | None] = contextvars.ContextVar("request_id", default=None)

_SANE_ID = re.compile(r"[A-Za-z0-9._-]{1,128}")
TEXT_FORMAT = "%(asctime)s %(levelname)s %(name)s [%(request_id)s]: %(message)s"

access_log = logging.getLogger("service.access")

# Attributes every LogRecord has; anything else on a record came from ``extra=``.
_RECORD_ATTRS = frozenset(logging.makeLogRecord({}).__dict__) | {"message", "asctime"}
_SKIPPED_EXTRAS = frozenset({"request_id", "color_message"})  # ours; uvicorn's coloured copy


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
            "ts": datetime.fromtimestamp(record.created, timezone.utc).isoformat(
                timespec="milliseconds"
            ),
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
