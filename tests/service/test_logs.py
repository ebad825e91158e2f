"""Log records as JSON lines carrying the request id; which client request ids are kept."""

from __future__ import annotations

import contextvars
import json
import logging
import sys

import pytest

from service.logs import REQUEST_ID, JsonFormatter, RequestIdFilter, sane_request_id


def record(message: str, *args: object, **extra: object) -> logging.LogRecord:
    rec = logging.LogRecord("service.test", logging.WARNING, __file__, 1, message, args, None)
    rec.__dict__.update(extra)
    return rec


def formatted(rec: logging.LogRecord) -> dict:
    RequestIdFilter().filter(rec)
    line = JsonFormatter().format(rec)
    assert "\n" not in line
    return json.loads(line)


def test_a_record_is_one_json_object_with_the_request_id() -> None:
    def in_request() -> dict:
        REQUEST_ID.set("req-42")
        return formatted(record("%d sessions", 3, route="/v1/sessions", status=201))

    out = contextvars.copy_context().run(in_request)
    assert out["message"] == "3 sessions" and out["level"] == "warning"
    assert out["logger"] == "service.test" and out["request_id"] == "req-42"
    assert out["route"] == "/v1/sessions" and out["status"] == 201
    assert out["ts"].endswith("+00:00")
    assert "request_id" not in formatted(record("outside a request"))


def test_exceptions_are_kept_as_text() -> None:
    try:
        raise ValueError("bad\nthing")
    except ValueError:
        rec = record("failed")
        rec.exc_info = sys.exc_info()
    out = formatted(rec)
    assert "ValueError: bad" in out["exc_info"] and "Traceback" in out["exc_info"]


@pytest.mark.parametrize(
    ("value", "kept"),
    [("abc-DEF_1.2", True), ("x" * 128, True), ("x" * 129, False), ("", False), ("a b", False)],
)
def test_sane_request_ids(value: str, kept: bool) -> None:
    assert (sane_request_id(value) == value) is kept
