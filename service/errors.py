"""The error envelope of the HTTP contract (docs/http-api.md): every failure is
``{"error": {"code", "message", "details"}}``."""

from __future__ import annotations

import logging
import math
from collections.abc import Awaitable, Callable
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel
from starlette.exceptions import HTTPException as StarletteHTTPException

from client.wire import WireError
from service.inference.batching import DeadlineMissed, Overloaded
from service.planning import PlanningError
from service.policy import state_format
from service.policy.categories import CategoryNotServed, UnknownCategory
from service.policy.high_level import PolicyInputError
from service.policy.state_format import StateFormatUnknown, StateUnreadable
from service.session_step import NodeLimitReached
from service.sessions import (
    SessionCorrupt,
    SessionLimitReached,
    SessionNotFound,
    SessionStoreUnavailable,
)

log = logging.getLogger("service")


class RouteError(Exception):
    """The error a route raises: an HTTP status, an UPPER_SNAKE code, a message and details,
    answered in the envelope (and any headers given). The client's ``client.ApiError`` is what
    a caller gets from such an answer."""

    def __init__(
        self,
        status: int,
        code: str,
        message: str,
        details: Any = None,
        headers: dict[str, str] | None = None,
    ) -> None:
        super().__init__(message)
        self.status = status
        self.code = code
        self.message = message
        self.details = details
        self.headers = headers


class ErrorBody(BaseModel):
    code: str
    message: str
    details: Any = None


class ErrorResponse(BaseModel):
    """The envelope every 4xx (and the unexpected 5xx) carries."""

    error: ErrorBody


def error_response(status: int, code: str, message: str, details: Any = None) -> JSONResponse:
    details = _finite(jsonable_encoder(details))
    body = {"error": {"code": code, "message": message, "details": details}}
    return JSONResponse(body, status_code=status)


def _finite(obj: Any) -> Any:
    """JSON has no NaN or infinity: echo such inputs back as strings."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    return obj


#: OpenAPI ``responses=`` entry for routes: the envelope for each listed status.
def error_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    return {s: {"model": ErrorResponse, "description": "Error envelope"} for s in statuses}


_STATUS_CODES = {
    400: "BAD_REQUEST",
    401: "UNAUTHORIZED",
    403: "FORBIDDEN",
    404: "NOT_FOUND",
    405: "METHOD_NOT_ALLOWED",
    406: "NOT_ACCEPTABLE",
    408: "REQUEST_TIMEOUT",
    413: "PAYLOAD_TOO_LARGE",
    415: "UNSUPPORTED_MEDIA_TYPE",
    503: "SERVICE_UNAVAILABLE",
}


#: The detail of the 400 FastAPI raises when reading or decoding a request body fails.
_FASTAPI_BODY_ERROR = "There was an error parsing the body"


#: Validation error types the schemas raise (``service.api.schemas``) with a code of their own,
#: one robots rely on, instead of the generic VALIDATION_ERROR.
ERROR_TYPE_CODES = {
    "panorama_size": "INVALID_PANORAMA",
    "resolution_too_fine": "RESOLUTION_TOO_FINE",
}


def _validation_message(errors: list[dict[str, Any]]) -> tuple[str, str]:
    """The envelope's code and message for pydantic's errors: the first error with a code of
    its own (``ERROR_TYPE_CODES``), else the first error as VALIDATION_ERROR."""
    first = errors[0] if errors else {}
    if first.get("type") == "json_invalid":
        return "INVALID_JSON", f"request body is not valid JSON: {first.get('msg', '')}"
    coded = [e for e in errors if e.get("type") in ERROR_TYPE_CODES]
    code = ERROR_TYPE_CODES[coded[0]["type"]] if coded else "VALIDATION_ERROR"
    first = coded[0] if coded else first
    # A tagged union repeats its tag in the location (panorama.values.values): said once.
    parts = [str(p) for p in first.get("loc", ()) if p != "body"]
    loc = ".".join(p for i, p in enumerate(parts) if i == 0 or p != parts[i - 1]) or "body"
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    return code, f"{loc}: {first.get('msg', 'invalid')}{more}"


#: PolicyInputError codes that are not 422: a stopped session is a conflict, not bad input.
POLICY_CODE_STATUS = {"SESSION_STOPPED": 409}
#: WireError codes that are 413: the payload decodes, but is larger than the server takes.
WIRE_CODE_STATUS = {"GRID_TOO_LARGE": 413, "IMAGE_TOO_LARGE": 413, "IMAGES_TOO_LARGE": 413}


async def _route_error(_: Request, exc: RouteError) -> JSONResponse:
    response = error_response(exc.status, exc.code, exc.message, exc.details)
    if exc.headers:
        response.headers.update(exc.headers)
    return response


async def _wire_error(_: Request, exc: WireError) -> JSONResponse:
    status = WIRE_CODE_STATUS.get(exc.code, 422)
    return error_response(status, exc.code, exc.message, exc.details)


async def _planning_error(_: Request, exc: PlanningError) -> JSONResponse:
    return error_response(422, exc.code, exc.message, exc.details)


async def _policy_input(_: Request, exc: PolicyInputError) -> JSONResponse:
    status = POLICY_CODE_STATUS.get(exc.code, 422)
    return error_response(status, exc.code, exc.message, exc.details)


async def _unknown_category(_: Request, exc: UnknownCategory) -> JSONResponse:
    # The shape a schema's validation error has: the category is checked against the served
    # model's classes, which no schema knows.
    message = str(exc)
    error = {
        "type": "unknown_category",
        "loc": ["body", "category"],
        "msg": message,
        "input": exc.category[:200],
    }
    return error_response(422, "UNKNOWN_CATEGORY", f"category: {message}", [error])


async def _category_not_served(_: Request, exc: CategoryNotServed) -> JSONResponse:
    return error_response(
        409,
        "CATEGORY_NOT_SERVED",
        f"{exc}: send the panorama's values, or start a new session for one of its classes",
        {"category": exc.category, "categories": list(exc.categories)},
    )


async def _node_limit(_: Request, exc: NodeLimitReached) -> JSONResponse:
    return error_response(
        409,
        "NODE_LIMIT",
        f"{exc}; start a new session",
        {"nodes": exc.nodes, "max_nodes": exc.max_nodes},
    )


async def _overloaded(_: Request, exc: Overloaded) -> JSONResponse:
    response = error_response(
        503,
        "OVERLOADED",
        f"the model's queue is full ({exc.queued} images waiting): retry after the "
        "Retry-After seconds",
        {"queued": exc.queued, "requested": exc.requested, "max_queued": exc.max_queued},
    )
    response.headers["Retry-After"] = str(math.ceil(exc.retry_after_s))
    return response


async def _deadline_missed(_: Request, exc: DeadlineMissed) -> JSONResponse:
    return error_response(
        503,
        "DEADLINE_EXCEEDED",
        "the request's deadline would have passed before the model answered: dropped unrun",
        {"late_s": round(exc.late_s, 3)},
    )


async def _no_session(_: Request, exc: SessionNotFound) -> JSONResponse:
    return error_response(
        404, "SESSION_NOT_FOUND", "no such session (unknown, expired, evicted or deleted)"
    )


#: What a caller can do with a session that cannot be read: nothing but delete it.
_CORRUPT_HINT = "; delete it (DELETE /v1/sessions/{id}) and start a new session"


async def _corrupt_entry(_: Request, exc: SessionCorrupt) -> JSONResponse:
    log.warning("session %s...: %s", exc.session_id[:6], exc.reason)
    return error_response(
        409, "SESSION_CORRUPT", f"this session's stored entry cannot be read{_CORRUPT_HINT}"
    )


async def _unreadable_state(_: Request, exc: StateUnreadable) -> JSONResponse:
    log.warning("a session's stored state does not read: %s", exc)
    return error_response(
        409, "SESSION_CORRUPT", f"this session's stored state cannot be read{_CORRUPT_HINT}"
    )


async def _unknown_format(_: Request, exc: StateFormatUnknown) -> JSONResponse:
    return error_response(
        409,
        "SESSION_FORMAT_UNSUPPORTED",
        f"this session was stored in format {exc.found!r}, which this server version does not "
        "read (a newer server wrote it, as during a rolling upgrade): retry on an upgraded "
        "server, or delete the session",
        {"format": exc.found, "readable": sorted(state_format.READABLE_FORMATS)},
    )


async def _store_unavailable(_: Request, exc: SessionStoreUnavailable) -> JSONResponse:
    log.warning("session store unavailable: %s", exc)  # where and why: for the log only
    response = error_response(
        503, "SESSION_STORE_UNAVAILABLE", "the session store is unavailable; retry shortly"
    )
    response.headers["Retry-After"] = "1"
    return response


async def _session_limit(_: Request, exc: SessionLimitReached) -> JSONResponse:
    return error_response(
        429,
        "SESSION_LIMIT",
        f"this API key already has {exc.limit} open sessions, the most it may have; "
        "delete one (DELETE /v1/sessions/{id}) or let one expire",
        {"limit": exc.limit},
    )


async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
    errors = [
        {k: v for k, v in e.items() if k in ("type", "loc", "msg", "input")} for e in exc.errors()
    ]
    # Echoing a huge base64 input back would be useless; keep details small.
    for e in errors:
        if isinstance(e.get("input"), str) and len(e["input"]) > 200:
            e["input"] = e["input"][:200] + "..."
        elif not isinstance(e.get("input"), str | int | float | bool | type(None)):
            e.pop("input", None)
    code, message = _validation_message(errors)
    return error_response(422, code, message, errors)


async def _http(_: Request, exc: StarletteHTTPException) -> JSONResponse:
    if exc.status_code == 400 and exc.detail == _FASTAPI_BODY_ERROR:
        # FastAPI's answer to a body it cannot even decode (not UTF-8, say): the same
        # 422 INVALID_JSON as a body that decodes but does not parse.
        return error_response(422, "INVALID_JSON", "request body is not valid JSON text")
    code = _STATUS_CODES.get(exc.status_code, f"HTTP_{exc.status_code}")
    response = error_response(exc.status_code, code, str(exc.detail))
    if exc.headers:
        response.headers.update(exc.headers)
    return response


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    # The route template, not the path: without API keys a session id is a credential.
    where = getattr(request.scope.get("route"), "path", "an unmatched path")
    log.exception("unhandled error on %s %s", request.method, where)
    return error_response(500, "INTERNAL", "internal server error")


#: Every exception a route may raise, and the handler that turns it into the envelope.
HANDLERS: tuple[tuple[type[Exception], Callable[[Request, Any], Awaitable[JSONResponse]]], ...] = (
    (RouteError, _route_error),
    (WireError, _wire_error),
    (PlanningError, _planning_error),
    (PolicyInputError, _policy_input),
    (NodeLimitReached, _node_limit),
    (UnknownCategory, _unknown_category),
    (CategoryNotServed, _category_not_served),
    (Overloaded, _overloaded),
    (DeadlineMissed, _deadline_missed),
    (SessionNotFound, _no_session),
    (SessionCorrupt, _corrupt_entry),
    (StateFormatUnknown, _unknown_format),
    (StateUnreadable, _unreadable_state),
    (SessionStoreUnavailable, _store_unavailable),
    (SessionLimitReached, _session_limit),
    (RequestValidationError, _validation),
    (StarletteHTTPException, _http),
    (Exception, _unexpected),
)


def install_error_handlers(app: FastAPI) -> None:
    """Route every exception through the envelope; nothing escapes as a bare 500."""
    for exc_type, handler in HANDLERS:
        app.add_exception_handler(exc_type, handler)
