"""POST /v1/plan: fast-marching path planning on an uploaded occupancy grid."""

from __future__ import annotations

import asyncio
import time

from fastapi import APIRouter

from service.api.deps import MetricsDep, SettingsDep
from service.api.schemas import PlanRequest, PlanResponse, Pose
from service.config import Settings
from service.errors import error_responses
from service.planning import plan as fmm_plan

router = APIRouter(tags=["plan"])


@router.post("/v1/plan", response_model=PlanResponse, responses=error_responses(413, 422))
async def plan(body: PlanRequest, settings: SettingsDep, metrics: MetricsDep) -> PlanResponse:
    """Geodesic distance, waypoints and the next action from start to the nearest goal.

    Failures are 422 with Nav2's codes: START_OUTSIDE_MAP, GOAL_OUTSIDE_MAP, START_OCCUPIED,
    GOAL_OCCUPIED, NO_VALID_PATH, INVALID_MAP.
    """
    response = await asyncio.to_thread(_plan, body, settings)
    metrics.planning_seconds.observe(response.planning_ms / 1000.0)
    return response


def _plan(body: PlanRequest, settings: Settings) -> PlanResponse:
    grid = body.map.decode(settings.max_grid_cells)
    heading = body.start.heading_rad if isinstance(body.start, Pose) else None
    t0 = time.perf_counter()
    result = fmm_plan(
        grid,
        (body.start.x, body.start.y),
        body.goals(),
        heading_rad=heading,
        agent_radius_m=body.agent_radius_m,
        goal_tolerance_m=body.goal_tolerance_m,
        unknown=body.unknown,
    )
    planning_ms = (time.perf_counter() - t0) * 1000.0
    return PlanResponse(
        distance_m=result.distance_m,
        path_xy=result.path_xy.tolist(),
        next_action=result.next_action,
        planning_ms=planning_ms,
        goal_index=result.goal_index,
        reached=result.reached,
    )
