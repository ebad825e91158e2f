"""Liveness, readiness and Prometheus metrics."""

from __future__ import annotations

import logging

from fastapi import APIRouter, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from service.api.deps import MetricsDep, StateDep, StoreDep
from service.api.schemas import Status
from service.errors import RouteError, error_responses
from service.sessions import SessionStoreUnavailable

router = APIRouter(tags=["health"])
log = logging.getLogger("service")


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
        await state.sessions.ping()
    except SessionStoreUnavailable as exc:
        raise RouteError(503, "NOT_READY", f"the session store is unavailable: {exc}") from None
    return Status(status="ready")


@router.get("/metrics", response_class=Response)
async def metrics(m: MetricsDep, store: StoreDep) -> Response:
    """Prometheus text format."""
    try:
        m.sessions_open.set(await store.count())
    except SessionStoreUnavailable as exc:  # scrapes keep working; the gauge keeps its last value
        log.warning("vlv_sessions_open not updated: %s", exc)
    return Response(generate_latest(m.registry), media_type=CONTENT_TYPE_LATEST)
