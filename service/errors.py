"""The error envelope of API.md: every failure is ``{"error": {"code", "message", "details"}}``."""

from __future__ import annotations

import logging
import math
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from client.wire import WireError
from service.planning import PlanningError
from service.policy.high_level import PolicyInputError
from service.sessions import SessionLimitReached, SessionNotFound, SessionStoreUnavailable

log = logging.getLogger("service")


class ApiError(Exception):
    """An error with an HTTP status and an UPPER_SNAKE code, raised anywhere below a route."""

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
    413: "PAYLOAD_TOO_LARGE",
    415: "UNSUPPORTED_MEDIA_TYPE",
    503: "SERVICE_UNAVAILABLE",
}


#: The detail of the 400 FastAPI raises when reading or decoding a request body fails.
_FASTAPI_BODY_ERROR = "There was an error parsing the body"


def _validation_message(errors: list[dict[str, Any]]) -> tuple[str, str]:
    first = errors[0] if errors else {}
    if first.get("type") == "json_invalid":
        return "INVALID_JSON", f"request body is not valid JSON: {first.get('msg', '')}"
    loc = ".".join(str(p) for p in first.get("loc", ()) if p != "body") or "body"
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    return "VALIDATION_ERROR", f"{loc}: {first.get('msg', 'invalid')}{more}"


def install_error_handlers(app: FastAPI) -> None:
    """Route every exception through the envelope; nothing escapes as a bare 500."""

    @app.exception_handler(ApiError)
    async def _api_error(_: Request, exc: ApiError) -> JSONResponse:
        response = error_response(exc.status, exc.code, exc.message, exc.details)
        if exc.headers:
            response.headers.update(exc.headers)
        return response

    @app.exception_handler(WireError)
    async def _wire_error(_: Request, exc: WireError) -> JSONResponse:
        status = 413 if exc.code in ("GRID_TOO_LARGE", "IMAGE_TOO_LARGE") else 422
        return error_response(status, exc.code, exc.message, exc.details)

    @app.exception_handler(PlanningError)
    async def _planning_error(_: Request, exc: PlanningError) -> JSONResponse:
        return error_response(422, exc.code, exc.message, exc.details)

    @app.exception_handler(SessionNotFound)
    async def _no_session(_: Request, exc: SessionNotFound) -> JSONResponse:
        return error_response(
            404, "SESSION_NOT_FOUND", "no such session (unknown, expired, evicted or deleted)"
        )

    @app.exception_handler(SessionStoreUnavailable)
    async def _store_unavailable(_: Request, exc: SessionStoreUnavailable) -> JSONResponse:
        log.warning("session store unavailable: %s", exc)  # where and why: for the log only
        response = error_response(
            503, "SESSION_STORE_UNAVAILABLE", "the session store is unavailable; retry shortly"
        )
        response.headers["Retry-After"] = "1"
        return response

    @app.exception_handler(SessionLimitReached)
    async def _session_limit(_: Request, exc: SessionLimitReached) -> JSONResponse:
        return error_response(
            429,
            "SESSION_LIMIT",
            f"this API key already has {exc.limit} open sessions, the most it may have; "
            "delete one (DELETE /v1/sessions/{id}) or let one expire",
            {"limit": exc.limit},
        )

    @app.exception_handler(PolicyInputError)
    async def _policy_input(_: Request, exc: PolicyInputError) -> JSONResponse:
        return error_response(exc.status, exc.code, exc.message, exc.details)

    @app.exception_handler(RequestValidationError)
    async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [
            {k: v for k, v in e.items() if k in ("type", "loc", "msg", "input")}
            for e in exc.errors()
        ]
        # Echoing a huge base64 input back would be useless; keep details small.
        for e in errors:
            if isinstance(e.get("input"), str) and len(e["input"]) > 200:
                e["input"] = e["input"][:200] + "..."
            elif not isinstance(e.get("input"), str | int | float | bool | type(None)):
                e.pop("input", None)
        code, message = _validation_message(errors)
        return error_response(422, code, message, errors)

    @app.exception_handler(StarletteHTTPException)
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

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        # The route template, not the path: without API keys a session id is a credential.
        where = getattr(request.scope.get("route"), "path", "an unmatched path")
        log.exception("unhandled error on %s %s", request.method, where)
        return error_response(500, "INTERNAL", "internal server error")


class BodySizeLimit:
    """ASGI middleware: 413 for bodies over ``max_bytes``, by Content-Length or while streaming."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    length = int(value)
                except ValueError:
                    length = -1
                if length > self.max_bytes:
                    await self._reject(send, length)
                    return
        received = 0
        started = False

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    raise BodyTooLarge(received, self.max_bytes)
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except BodyTooLarge:
            # Raised while reading outside a route's handling (a route turns it into the 413
            # envelope itself, since it is an HTTPException).
            if not started:
                await self._reject(send, received)

    async def _reject(self, send: Send, length: int) -> None:
        response = error_response(
            413,
            "PAYLOAD_TOO_LARGE",
            f"request body of {length} bytes exceeds the limit of {self.max_bytes} bytes",
            {"max_bytes": self.max_bytes},
        )
        await send({"type": "http.response.start", "status": 413, "headers": response.raw_headers})
        await send({"type": "http.response.body", "body": response.body})


class BodyTooLarge(StarletteHTTPException):
    """A streamed body passed the limit; FastAPI re-raises HTTPExceptions met while reading."""

    def __init__(self, received: int, max_bytes: int) -> None:
        super().__init__(
            413, f"request body of over {received} bytes exceeds the limit of {max_bytes} bytes"
        )
