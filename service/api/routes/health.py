"""Liveness, readiness and Prometheus metrics."""

from __future__ import annotations

from fastapi import APIRouter, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from service.api.deps import MetricsDep, StateDep
from service.api.schemas import Status
from service.errors import ApiError, error_responses

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Status)
async def healthz() -> Status:
    """200 while the process runs."""
    return Status(status="ok")


@router.get("/readyz", response_model=Status, responses=error_responses(503))
async def readyz(state: StateDep) -> Status:
    """200 once the model is loaded, 503 before (or if loading failed)."""
    if state.value_model is None:
        reason = state.load_error or "the model is still loading"
        raise ApiError(503, "NOT_READY", reason)
    return Status(status="ready")


@router.get("/metrics", response_class=Response)
async def metrics(m: MetricsDep) -> Response:
    """Prometheus text format."""
    return Response(generate_latest(m.registry), media_type=CONTENT_TYPE_LATEST)
