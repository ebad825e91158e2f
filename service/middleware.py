"""The ASGI middleware stack, in one place and in order: :func:`install_middleware`.

A request passes through, outermost first:

1. :class:`RequestContext`: gives the request its id (the client's ``X-Request-ID`` when sane,
   else a fresh one), puts it in the log context and on every response with the security
   headers (``service.security.SECURITY_HEADERS``), writes the access line,
   and answers an exception that escaped everything below with the 500 envelope, logged, on a
   connection that stays open;
2. :class:`RequestMetrics`: request count and latency per route template;
3. CORS (Starlette's ``CORSMiddleware``), only when ``VLV_CORS_ORIGINS`` is set: it answers
   preflights, which carry no key, and decorates 401s so browsers can read them;
4. :class:`ApiKeyAuth`: 401 for a request without a known key, before routing and before the
   body is read; it records the caller's principal for the routes;
5. :class:`BodyLimits`: 413 for a body over ``max_body_bytes`` (by Content-Length or while
   streaming), 408 for one that has not arrived ``body_timeout_s`` after the request's head;

then the routes and their exception handlers (``service.errors``).
"""

from __future__ import annotations

import asyncio
import logging
import time
import uuid

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from starlette.datastructures import MutableHeaders
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import Response
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.config import Settings
from service.errors import error_response
from service.logs import REQUEST_ID, access_log, sane_request_id
from service.security import (
    PRINCIPAL_KEY,
    SECURITY_HEADERS,
    UNAUTHORIZED_MESSAGE,
    KeyRing,
    is_open_path,
)
from service.telemetry import Metrics

log = logging.getLogger("service")

#: Where RequestContext notes a request's arrival (``time.monotonic()``) in its scope's state:
#: request deadlines (``X-Request-Timeout``) count from it.
ARRIVED_KEY = "arrived"

#: The requests being served now: request id -> (method, path, start time), and those whose
#: handling was cancelled (a shutdown's grace ran out): the shutdown names them.
IN_FLIGHT: dict[str, tuple[str, str, float]] = {}
CANCELLED: list[tuple[str, str, float]] = []


def install_middleware(app: FastAPI, settings: Settings, keys: KeyRing, metrics: Metrics) -> None:
    """Wrap the app in the stack above (Starlette adds middleware outermost last)."""
    app.add_middleware(
        BodyLimits, max_bytes=settings.max_body_bytes, timeout_s=settings.body_timeout_s
    )
    app.add_middleware(ApiKeyAuth, keys=keys)
    origins = [o.strip() for o in settings.cors_origins.split(",") if o.strip()]
    if origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=origins,
            allow_methods=["GET", "POST", "DELETE"],
            allow_headers=["Authorization", "Content-Type", settings.request_id_header],
            expose_headers=[settings.request_id_header],
        )
    app.add_middleware(RequestMetrics, metrics=metrics)
    app.add_middleware(RequestContext, header=settings.request_id_header)


def _route_template(scope: Scope) -> str:
    """The matched route's template (``/v1/sessions/{session_id}``), never the raw path.

    The router writes the route into the shared scope; "unmatched" for 404s and 401s. Without
    API keys a session id is a credential, so raw paths stay out of logs and metrics.
    """
    return getattr(scope.get("route"), "path", "unmatched")


def _header(scope: Scope, name: bytes) -> str | None:
    """The first value of a request header (``name`` lower-case), or None."""
    for key, value in scope.get("headers", ()):
        if key == name:
            return value.decode("latin-1")
    return None


class _HttpMiddleware:
    """Base of the middleware here: HTTP requests go to ``handle``, anything else passes."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        await self.handle(scope, receive, send)

    async def handle(self, scope: Scope, receive: Receive, send: Send) -> None:
        raise NotImplementedError


class RequestContext(_HttpMiddleware):
    """Request id (contextvar + response header), the security headers on every response
    (pages of any route or mount alike) and the access line; outermost."""

    def __init__(self, app: ASGIApp, header: str = "X-Request-ID") -> None:
        super().__init__(app)
        self.header = header
        self._header_bytes = header.lower().encode("latin-1")

    async def handle(self, scope: Scope, receive: Receive, send: Send) -> None:
        request_id = sane_request_id(_header(scope, self._header_bytes)) or uuid.uuid4().hex
        # Not reset on the way out: each request runs in its own task (uvicorn, TestClient), and
        # what is logged after this returns (the 500 handler, uvicorn's traceback) keeps the id.
        REQUEST_ID.set(request_id)
        t0 = time.perf_counter()
        scope.setdefault("state", {})[ARRIVED_KEY] = time.monotonic()  # deadlines count from it
        key = f"{request_id}@{id(scope)}"  # clients may reuse their ids
        IN_FLIGHT[key] = (scope["method"], scope["path"], t0)
        status = 500
        started = False

        async def send_with_id(message: Message) -> None:
            nonlocal status, started
            if message["type"] == "http.response.start":
                started = True
                status = message["status"]
                headers = MutableHeaders(scope=message)
                headers[self.header] = request_id
                headers.update(SECURITY_HEADERS)
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        except asyncio.CancelledError:
            CANCELLED.append(IN_FLIGHT[key])
            raise
        except Exception:
            if started:
                raise  # mid-response: only dropping the connection can tell the client
            # Answered here, not by Starlette's error middleware outside: the 500 carries the
            # request id, and the exception stops here, so the server keeps the connection
            # open (re-raised, uvicorn would close it and the client's next request on it
            # would fail).
            log.exception("unhandled error on %s %s", scope["method"], _route_template(scope))
            response = error_response(500, "INTERNAL", "internal server error")
            await response(scope, receive, send_with_id)
        finally:
            IN_FLIGHT.pop(key, None)
            if access_log.isEnabledFor(logging.INFO):
                _log_access(scope, status, (time.perf_counter() - t0) * 1e3)


def _log_access(scope: Scope, status: int, ms: float) -> None:
    route = _route_template(scope)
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


class RequestMetrics(_HttpMiddleware):
    """Request count and latency per route template."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        super().__init__(app)
        self.metrics = metrics

    async def handle(self, scope: Scope, receive: Receive, send: Send) -> None:
        t0 = time.perf_counter()
        status = 500

        async def send_with_status(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, send_with_status)
        finally:
            template = _route_template(scope)
            self.metrics.requests.labels(template, scope["method"], str(status)).inc()
            self.metrics.request_latency.labels(template).observe(time.perf_counter() - t0)


class ApiKeyAuth(_HttpMiddleware):
    """401 for requests without a known key; records the caller's principal.

    Every HTTP request gets ``scope["state"]["principal"]``: the key's principal id, or None
    when auth is off or the path is open. Deny by default: any path outside the open ones
    (unknown ones too) needs a key while keys are on. Missing, malformed and wrong keys get the
    same bytes.
    """

    def __init__(self, app: ASGIApp, keys: KeyRing) -> None:
        super().__init__(app)
        self.keys = keys

    async def handle(self, scope: Scope, receive: Receive, send: Send) -> None:
        principal = None
        if self.keys.enabled and not is_open_path(scope["path"]):
            principal = self.keys.principal(_header(scope, b"authorization"))
            if principal is None:
                response = error_response(401, "UNAUTHORIZED", UNAUTHORIZED_MESSAGE)
                response.headers["WWW-Authenticate"] = "Bearer"
                await response(scope, receive, send)
                return
        scope.setdefault("state", {})[PRINCIPAL_KEY] = principal
        await self.app(scope, receive, send)


class BodyLimits(_HttpMiddleware):
    """413 for bodies over ``max_bytes``; 408 for bodies not in ``timeout_s`` after the head.

    The deadline covers the whole body, not each read: a client that dribbles a byte a second
    is cut off as surely as one that stops. Once the body is in, reads (the routes' wait for a
    disconnect) are not timed.
    """

    def __init__(self, app: ASGIApp, max_bytes: int, timeout_s: float) -> None:
        super().__init__(app)
        self.max_bytes = max_bytes
        self.timeout_s = timeout_s

    async def handle(self, scope: Scope, receive: Receive, send: Send) -> None:
        declared = _header(scope, b"content-length")
        if declared is not None:
            try:
                length = int(declared)
            except ValueError:
                length = -1
            if length > self.max_bytes:
                await _send_now(send, _too_large(length, self.max_bytes))
                return
        deadline = time.monotonic() + self.timeout_s
        received = 0
        body_done = False
        started = False

        async def limited_receive() -> Message:
            nonlocal received, body_done
            if body_done:
                return await receive()
            try:
                message = await asyncio.wait_for(receive(), deadline - time.monotonic())
            except asyncio.TimeoutError:  # not TimeoutError before 3.11
                raise BodyTimeout(received, self.timeout_s) from None
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                body_done = not message.get("more_body", False)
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
            # Raised while reading outside a route's handling (a route turns these into their
            # envelopes itself, since they are HTTPExceptions).
            if not started:
                await _send_now(send, _too_large(received, self.max_bytes))
        except BodyTimeout as exc:
            if not started:
                response = error_response(408, "REQUEST_TIMEOUT", str(exc.detail))
                response.headers["Connection"] = "close"
                await _send_now(send, response)


def _too_large(length: int, max_bytes: int) -> Response:
    return error_response(
        413,
        "PAYLOAD_TOO_LARGE",
        f"request body of {length} bytes exceeds the limit of {max_bytes} bytes",
        {"max_bytes": max_bytes},
    )


async def _send_now(send: Send, response: Response) -> None:
    """Send a small complete response through the raw ASGI ``send``."""
    await send(
        {
            "type": "http.response.start",
            "status": response.status_code,
            "headers": response.raw_headers,
        }
    )
    await send({"type": "http.response.body", "body": response.body})


class BodyTooLarge(StarletteHTTPException):
    """A streamed body passed the limit; FastAPI re-raises HTTPExceptions met while reading."""

    def __init__(self, received: int, max_bytes: int) -> None:
        super().__init__(
            413, f"request body of over {received} bytes exceeds the limit of {max_bytes} bytes"
        )


class BodyTimeout(StarletteHTTPException):
    """The body did not arrive in time; the connection is closed after the 408."""

    def __init__(self, received: int, timeout_s: float) -> None:
        super().__init__(
            408,
            f"the request body did not arrive within {timeout_s:g} s ({received} bytes came)",
            headers={"Connection": "close"},
        )
