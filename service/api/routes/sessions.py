"""Sessions: create, list, step (``next_goal``, the high-level policy), read, draw and delete.

Each route on one session answers 404 SESSION_NOT_FOUND for another key's session, exactly as
for an unknown id (``check_owner``).
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import asdict
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Query, Request, Response

from client.detections import Detection
from service.api.deps import (
    MetricsDep,
    PrincipalDep,
    SettingsDep,
    StateDep,
    StoreDep,
    require_value_model,
)
from service.api.schemas import (
    NextGoalRequest,
    NextGoalResponse,
    NodeView,
    PanoramaImages,
    PanoramaValues,
    Pose,
    SessionCreate,
    SessionCreated,
    SessionList,
    SessionSummary,
    SessionView,
)
from service.api.session_access import change_token, check_may_delete, check_owner
from service.api.waiting import request_deadline, while_wanted
from service.config import Settings
from service.errors import RouteError, error_responses
from service.pictures import render_session_png, session_picture
from service.policy import SessionConfig, SessionState, StateUnreadable
from service.policy.categories import UnknownCategory
from service.session_step import GoalCall, StepLimits, step_session
from service.sessions import SessionCorrupt, SessionInfo, SessionNotFound, SessionStore

log = logging.getLogger("service")
router = APIRouter(tags=["sessions"])
#: The list, which the contract (docs/http-api.md) and the document give with the live view
#: whose index page polls it.
listing = APIRouter(tags=["view"])


@router.post(
    "/v1/sessions",
    status_code=201,
    response_model=SessionCreated,
    responses=error_responses(422, 429, 503),
)
async def create_session(
    body: SessionCreate,
    store: StoreDep,
    settings: SettingsDep,
    principal: PrincipalDep,
    app_state: StateDep,
) -> SessionCreated:
    """Start a search for one category, one of the served model's classes (``GET /v1/model``
    lists them; another is 422 ``UNKNOWN_CATEGORY``); returns an unguessable session id.

    With API keys on, the session belongs to the caller's key (other keys get 404 for it), and a
    key may hold ``max_sessions_per_key`` open sessions: one more is 429 ``SESSION_LIMIT``.
    Without keys there is no per-key cap (``max_sessions`` with LRU eviction bounds the store).
    Without ``stop_distance_m``, the session stops at the served calibration's distance for its
    method and category (``GET /v1/model`` lists them).
    """
    options = body.model_dump(exclude={"category", "method", "lambdas"})
    options["distance_range_m"] = tuple(options["distance_range_m"])
    try:
        config = SessionConfig.create(
            body.category,
            body.method,
            body.lambdas,
            stop_distances=app_state.stop_distances,
            categories=app_state.categories,
            **options,
        )
    except UnknownCategory:
        raise  # 422 UNKNOWN_CATEGORY
    except ValueError as exc:
        raise RouteError(422, "INVALID_SESSION_CONFIG", str(exc)) from None
    max_owned = settings.max_sessions_per_key if principal is not None else None
    session_id = await store.create(
        SessionState(config).to_bytes(), owner=principal, max_owned=max_owned
    )
    return SessionCreated(session_id=session_id, config=asdict(config))


@listing.get(
    "/v1/sessions",
    response_model=SessionList,
    responses=error_responses(403, 422, 503),
)
async def list_sessions(
    store: StoreDep,
    principal: PrincipalDep,
    app_state: StateDep,
    settings: SettingsDep,
    limit: Annotated[int, Query(ge=1, le=500, description="At most this many.")] = 100,
) -> SessionList:
    """The caller's live sessions, most recently used first: category, method, status, size.

    With API keys on, only the sessions of the caller's key. Without keys, 403
    ``LISTING_DISABLED`` unless the operator set ``VLV_LIST_SESSIONS_WITHOUT_KEYS`` (then every
    session). A session this server cannot read is left out (``count`` still counts it).
    Listing does not count as use.
    """
    if principal is None and not settings.list_sessions_without_keys:
        raise RouteError(
            403,
            "LISTING_DISABLED",
            "listing sessions is off on this server: without API keys it would show every "
            "session to anyone who asks. Open a session's live view by its id "
            "(/v1/sessions/{id}/view), or the operator turns on API keys or "
            "VLV_LIST_SESSIONS_WITHOUT_KEYS",
        )
    cache = app_state.summaries
    summaries = []
    for info in await store.list(principal, limit):
        changed = change_token(info)
        meta = cache.get(info.session_id, changed)
        if meta is None:  # a session's summary is read once per change, not at every poll
            meta = await _summary(store, info)
            if meta is None:
                continue
            cache.put(info.session_id, changed, meta)
        summaries.append(
            SessionSummary(
                session_id=info.session_id,
                created=info.created,
                last_used=info.last_used,
                **meta,
            )
        )
    return SessionList(sessions=summaries, count=await store.count(principal))


async def _summary(store: SessionStore, info: SessionInfo) -> dict[str, Any] | None:
    """What the list shows of a session, or None to leave it out: gone since the listing, or
    an entry this server cannot read (logged: the list itself never fails for it)."""
    try:
        return SessionState.summary(await store.peek(info.session_id))
    except SessionNotFound:  # deleted or expired since the listing
        return None
    except (SessionCorrupt, StateUnreadable) as exc:
        reason = exc.reason if isinstance(exc, SessionCorrupt) else str(exc)
        log.warning("listing skipped session %s...: %s", info.session_id[:6], reason)
        return None


@router.post(
    "/v1/sessions/{session_id}/next_goal",
    response_model=NextGoalResponse,
    responses=error_responses(404, 409, 413, 422, 503),
)
async def next_goal(
    session_id: str,
    body: NextGoalRequest,
    store: StoreDep,
    app_state: StateDep,
    settings: SettingsDep,
    metrics: MetricsDep,
    principal: PrincipalDep,
    request: Request,
) -> NextGoalResponse:
    """Add the panorama's node (and maybe stop), then pop the best direction and return goals.

    A panorama adds a node: at ``max_nodes_per_session`` already that is 409 ``NODE_LIMIT``,
    and the session is left as it was.
    """
    await check_owner(store, session_id, principal)  # 404 before decoding or model time
    panorama = body.panorama
    images = panorama.images if isinstance(panorama, PanoramaImages) else None
    call = GoalCall(
        pose=(body.pose.x, body.pose.y, body.pose.heading_rad),
        images=images,
        values=panorama.values if isinstance(panorama, PanoramaValues) else None,
        detections=None
        if body.detections is None
        else [[Detection(d.category, d.score, d.distance_m) for d in im] for im in body.detections],
        map=body.map,
        feedback=body.feedback,
    )
    value_model = require_value_model(app_state) if images is not None else None
    deadline = request_deadline(request) if images is not None else None
    limits = step_limits(settings)
    work = step_session(store, session_id, call, limits, value_model, deadline and deadline.at)
    outcome = await while_wanted(request, work, deadline) if images is not None else await work
    for phase, ms in outcome.timings_ms.items():
        metrics.next_goal_phase.labels(phase).observe(ms / 1e3)
    state = outcome.state
    return NextGoalResponse(
        **outcome.decision.to_dict(),
        status=state.status,
        heap_size=state.graph.heap_size,
        nodes=len(state.graph),
        timings_ms=outcome.timings_ms,
    )


@router.get(
    "/v1/sessions/{session_id}",
    response_model=SessionView,
    responses=error_responses(404, 409, 503),
)
async def get_session(session_id: str, store: StoreDep, principal: PrincipalDep) -> SessionView:
    """The graph: nodes with their 12 values and current scores, the open heap, the status."""
    await check_owner(store, session_id, principal)
    state = SessionState.from_bytes(await store.load(session_id))
    scores = await asyncio.to_thread(state.current_scores)
    g = state.graph
    nodes = [
        NodeView(
            id=n,
            xy=g.xy[n].tolist(),
            heading_rad=float(g.heading0[n]),
            values=g.values[n].tolist(),
            detections=g.detections[n].tolist(),
            scores=[float(s) if np.isfinite(s) else None for s in scores[n]],
            open=g.open[n].tolist(),
            parent=int(g.parent[n]),
        )
        for n in range(len(g))
    ]
    grid = state.grid
    return SessionView(
        session_id=session_id,
        status=state.status,
        config=asdict(state.config),
        nodes=nodes,
        edges=[list(e) for e in g.edges()],
        heap_size=g.heap_size,
        pops=state.pops,
        calls=state.calls,
        pose=None
        if state.pose is None
        else Pose(x=state.pose[0], y=state.pose[1], heading_rad=state.pose[2]),
        last=None if state.last is None else state.last.to_dict(),
        map=None
        if grid is None
        else {
            "shape": list(grid.shape),
            "resolution_m": grid.resolution_m,
            "origin_xy": list(grid.origin_xy),
        },
    )


@router.get(
    "/v1/sessions/{session_id}/map.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}, **error_responses(404, 409, 422, 503)},
)
async def session_map(
    session_id: str,
    store: StoreDep,
    principal: PrincipalDep,
    max_side_px: Annotated[int, Query(ge=64, le=4096, description="Longer side, pixels.")] = 800,
) -> Response:
    """A picture of the session (like the seed's Figure S1): the map, the nodes and edges, each
    node's 12 direction scores as rays, the agent's pose and the last goals."""
    await check_owner(store, session_id, principal)
    state = SessionState.from_bytes(await store.load(session_id))
    png = await asyncio.to_thread(_map_png, state, max_side_px)
    return Response(png, media_type="image/png")


def _map_png(state: SessionState, max_side_px: int) -> bytes:
    return render_session_png(session_picture(state), max_side_px=max_side_px)


@router.delete("/v1/sessions/{session_id}", status_code=204, responses=error_responses(404, 503))
async def delete_session(session_id: str, store: StoreDep, principal: PrincipalDep) -> Response:
    """Forget the session; later calls get 404 SESSION_NOT_FOUND. A session this server cannot
    read (409 ``SESSION_CORRUPT`` or ``SESSION_FORMAT_UNSUPPORTED`` elsewhere) is deleted too."""
    await check_may_delete(store, session_id, principal)
    async with store.lock(session_id):
        await store.delete(session_id)
    return Response(status_code=204)


def step_limits(settings: Settings) -> StepLimits:
    """What one ``next_goal`` call may cost, from the settings."""
    return StepLimits(
        max_grid_cells=settings.max_grid_cells,
        max_image_side=settings.max_image_side,
        max_request_pixels=settings.max_request_pixels,
        max_nodes=settings.max_nodes_per_session,
    )
