"""Liveness, readiness and Prometheus metrics."""

from __future__ import annotations

import asyncio
import logging

from fastapi import APIRouter, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from service.api.deps import MetricsDep, StateDep, StoreDep
from service.api.schemas import Status
from service.errors import RouteError, error_responses
from service.sessions import SessionStoreUnavailable

router = APIRouter(tags=["health"])
log = logging.getLogger("service")

#: /readyz waits this long for the session store to answer, so a probe always gets an answer
#: well within its own timeout, however long the store's client would wait (and retry).
STORE_PING_S = 1.5


@router.get("/healthz", response_model=Status)
async def healthz() -> Status:
    """200 while the process runs."""
    return Status(status="ok")


@router.get("/readyz", response_model=Status, responses=error_responses(503))
async def readyz(state: StateDep) -> Status:
    """200 once the model is loaded and the session store answers, 503 before (or if not)."""
    if state.value_model is None:
        reason = state.load_error or "the model is still loading"
        raise RouteError(503, "NOT_READY", reason)
    try:
        await asyncio.wait_for(state.sessions.ping(), STORE_PING_S)
    except (SessionStoreUnavailable, asyncio.TimeoutError) as exc:  # not TimeoutError before 3.11
        # Where the store is (and why it failed) is for the log, not for whoever probes.
        log.warning("not ready: session store: %s", exc or f"no answer in {STORE_PING_S:g} s")
        raise RouteError(503, "NOT_READY", "session store unavailable") from None
    return Status(status="ready")


@router.get("/metrics", response_class=Response)
async def metrics(m: MetricsDep, store: StoreDep) -> Response:
    """Prometheus text format."""
    try:
        m.sessions_open.set(await store.count())
    except SessionStoreUnavailable as exc:  # scrapes keep working; the gauge keeps its last value
        log.warning("vlv_sessions_open not updated: %s", exc)
    return Response(generate_latest(m.registry), media_type=CONTENT_TYPE_LATEST)
