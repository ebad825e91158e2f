"""Sessions: the high-level policy behind /next_goal (seed S1.1, S1.3)."""

from __future__ import annotations

import asyncio
import time
from dataclasses import asdict
from typing import Annotated

import numpy as np
from fastapi import APIRouter, Query, Response

from client.grid import OccupancyGrid
from client.wire import decode_image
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
    Pose,
    SessionCreate,
    SessionCreated,
    SessionView,
)
from service.categories import CATEGORIES
from service.errors import ApiError, error_responses
from service.policy import Decision, Detection, SessionConfig, SessionState
from service.policy.render import SessionPicture, render_session_png
from service.policy.topological_graph import DIRECTIONS
from service.sessions import SessionNotFound, SessionStore

router = APIRouter(tags=["sessions"])


@router.post(
    "/v1/sessions",
    status_code=201,
    response_model=SessionCreated,
    responses=error_responses(422, 429),
)
async def create_session(
    body: SessionCreate, store: StoreDep, settings: SettingsDep, principal: PrincipalDep
) -> SessionCreated:
    """Start a search for one category; returns an unguessable session id.

    With API keys on, the session belongs to the caller's key (other keys get 404 for it), and a
    key may hold ``max_sessions_per_key`` open sessions: one more is 429 ``SESSION_LIMIT``.
    Without keys there is no per-key cap (``max_sessions`` with LRU eviction bounds the store).
    """
    if body.category not in CATEGORIES:
        raise ApiError(
            422,
            "UNKNOWN_CATEGORY",
            f"unknown category {body.category!r}; one of {', '.join(CATEGORIES)}",
            {"categories": list(CATEGORIES)},
        )
    options = body.model_dump(exclude={"category", "method", "lambdas"})
    options["distance_range_m"] = tuple(options["distance_range_m"])
    try:
        config = SessionConfig.create(body.category, body.method, body.lambdas, **options)
    except ValueError as exc:
        raise ApiError(422, "INVALID_SESSION_CONFIG", str(exc)) from None
    max_owned = settings.max_sessions_per_key if principal is not None else None
    session_id = await store.create(
        SessionState(config).to_bytes(), owner=principal, max_owned=max_owned
    )
    return SessionCreated(session_id=session_id, config=asdict(config))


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
) -> NextGoalResponse:
    """Add the panorama's node (and maybe stop), then pop the best direction and return goals."""
    await _check_owner(store, session_id, principal)  # 404 before decoding or model time
    panorama = body.panorama
    if panorama is not None:
        count = len(panorama.images if isinstance(panorama, PanoramaImages) else panorama.values)
        if count != DIRECTIONS:
            raise ApiError(
                422,
                "INVALID_PANORAMA",
                f"a panorama has {DIRECTIONS} images or values, got {count}",
                {"count": count},
            )
    t0 = time.perf_counter()
    grid, images = await asyncio.to_thread(
        _decode, body, settings.max_grid_cells, settings.max_image_side
    )
    t1 = time.perf_counter()
    all_values = None  # (12, classes): the model scores every class; the session picks one
    if images is not None:
        all_values = (await require_value_model(app_state).predict(images)).max(axis=2)
    elif panorama is not None:
        all_values = np.asarray(panorama.values, np.float64)[:, None]
    t2 = time.perf_counter()
    detections = None
    if body.detections is not None:
        detections = [
            [Detection(d.category, d.score, d.distance_m) for d in image]
            for image in body.detections
        ]

    async with store.lock(session_id):
        state_bytes = await store.load(session_id)
        decision, state, new_bytes = await asyncio.to_thread(
            _advance,
            state_bytes,
            body,
            grid,
            all_values,
            images is not None,
            detections,
            settings.max_nodes_per_session,
        )
        await store.save(session_id, new_bytes)
    t3 = time.perf_counter()
    timings = {"decode": (t1 - t0) * 1e3, "model": (t2 - t1) * 1e3, "policy": (t3 - t2) * 1e3}
    for phase, ms in timings.items():
        metrics.next_goal_phase.labels(phase).observe(ms / 1e3)
    return NextGoalResponse(
        **decision.to_dict(),
        status=state.status,
        heap_size=state.graph.heap_size,
        nodes=len(state.graph),
        timings_ms=timings,
    )


def _decode(
    body: NextGoalRequest, max_cells: int, max_side: int
) -> tuple[OccupancyGrid | None, list[np.ndarray] | None]:
    grid = body.map.decode(max_cells) if body.map is not None else None
    images = None
    if isinstance(body.panorama, PanoramaImages):
        images = [
            decode_image(text, max_side=max_side, index=i)
            for i, text in enumerate(body.panorama.images)
        ]
    return grid, images


def _advance(
    state_bytes: bytes,
    body: NextGoalRequest,
    grid: OccupancyGrid | None,
    all_values: np.ndarray | None,
    from_model: bool,
    detections: list[list[Detection]] | None,
    max_nodes: int,
) -> tuple[Decision, SessionState, bytes]:
    """Load, step and re-serialise the session (on a worker thread).

    A panorama adds a node: at ``max_nodes`` already that is 409 ``NODE_LIMIT``, raised before
    the state changes (the caller saves nothing).
    """
    state = SessionState.from_bytes(state_bytes)
    if all_values is not None and len(state.graph) >= max_nodes:
        raise ApiError(
            409,
            "NODE_LIMIT",
            f"the session already has {len(state.graph)} nodes, the most it may have; "
            "start a new session",
            {"nodes": len(state.graph), "max_nodes": max_nodes},
        )
    values = None
    if all_values is not None:
        column = CATEGORIES.index(state.config.category) if from_model else 0
        values = all_values[:, column]
    p = body.pose
    decision = state.step(
        (p.x, p.y, p.heading_rad),
        panorama_values=values,
        detections=detections,
        grid=grid,
        feedback=body.feedback,
    )
    return decision, state, state.to_bytes()


@router.get("/v1/sessions/{session_id}", response_model=SessionView, responses=error_responses(404))
async def get_session(session_id: str, store: StoreDep, principal: PrincipalDep) -> SessionView:
    """The graph: nodes with their 12 values and current scores, the open heap, the status."""
    await _check_owner(store, session_id, principal)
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
    responses={200: {"content": {"image/png": {}}}, **error_responses(404, 422)},
)
async def session_map(
    session_id: str,
    store: StoreDep,
    principal: PrincipalDep,
    max_side_px: Annotated[int, Query(ge=64, le=4096, description="Longer side, pixels.")] = 800,
) -> Response:
    """A picture of the session (like the seed's Figure S1): the map, the nodes and edges, each
    node's 12 direction scores as rays, the agent's pose and the last goals."""
    await _check_owner(store, session_id, principal)
    state = SessionState.from_bytes(await store.load(session_id))
    png = await asyncio.to_thread(_picture_png, state, max_side_px)
    return Response(png, media_type="image/png")


def _picture_png(state: SessionState, max_side_px: int) -> bytes:
    g, cfg, last = state.graph, state.config, state.last
    scores = state.current_scores()
    popped = None
    if last is not None and last.action == "goal":
        popped = (last.node, last.direction)
    picture = SessionPicture(
        grid=state.grid,
        nodes_xy=g.xy,
        heading0_rad=g.heading0,
        scores=np.where(np.isfinite(scores), scores, 0.0),
        open=g.open,
        edges=g.edges(),
        pose=state.pose,
        goals_xy=last.goals_xy if last is not None else np.zeros((0, 2)),
        popped=popped,
        visited_xy=state.visited_xy,
        title=f"{cfg.category} | {cfg.method} | {len(g)} nodes | heap {g.heap_size} | "
        f"{state.status}",
    )
    return render_session_png(picture, max_side_px=max_side_px)


@router.delete("/v1/sessions/{session_id}", status_code=204, responses=error_responses(404))
async def delete_session(session_id: str, store: StoreDep, principal: PrincipalDep) -> Response:
    """Forget the session; later calls get 404 SESSION_NOT_FOUND."""
    await _check_owner(store, session_id, principal)
    async with store.lock(session_id):
        await store.delete(session_id)
    return Response(status_code=204)


async def _check_owner(store: SessionStore, session_id: str, principal: str | None) -> None:
    """404 SESSION_NOT_FOUND, exactly as for an unknown id, unless the caller owns the session.

    Without keys every session's owner and every caller's principal are None. An owner never
    changes, so checking once before the lock is enough.
    """
    if (await store.info(session_id)).owner != principal:
        raise SessionNotFound(session_id)
