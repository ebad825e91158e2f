"""What the live view of a session shows (``GET /v1/sessions/{id}/live``), as plain data.

The page at ``GET /v1/sessions/{id}/view`` draws it: the map (a small grey image), the graph's
nodes and edges, every direction with its score and the three terms of that score (value,
detection, spatial), the agent's pose and trail, the last short-term goals and the path the
planner finds to them from the pose, the session's status, counters (calls, distance
travelled, times) and what the robot saw at its newest node: its 12 images as small JPEG
thumbnails. Everything is in world metres and radians, with world +y up; the page does the
drawing.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import asdict
from typing import Any

import cv2
import numpy as np

from client.grid import OccupancyGrid
from client.vocabulary import DIRECTION_STEP_RAD, DIRECTIONS
from client.wire import b64encode
from service.pictures.canvas import cell_grays
from service.planning import PlanningError
from service.planning import plan as fmm_plan
from service.policy import SessionState

#: The map image's longer side at most, in pixels; a bigger map is subsampled (every k-th cell).
MAP_MAX_SIDE_PX = 1024


def _finite(value: float) -> float | None:
    """JSON has no infinity: None stands for it (a popped direction's score, no path)."""
    return float(value) if math.isfinite(value) else None


def map_version(grid: OccupancyGrid | None) -> str:
    """A short digest of the map's cells and frame: the page asks for the image only when it
    changed (``?map_version=``)."""
    if grid is None:
        return ""
    digest = hashlib.blake2b(digest_size=8)
    digest.update(np.ascontiguousarray(grid.data).tobytes())
    digest.update(repr((grid.shape, grid.resolution_m, grid.origin_xy)).encode())
    return digest.hexdigest()


def map_image(grid: OccupancyGrid, max_side_px: int = MAP_MAX_SIDE_PX) -> dict[str, Any]:
    """The map as a grey PNG (free light, occupied dark, unknown mid-grey), one pixel per cell
    or per k x k cells; image row 0 is grid row 0 (the lowest y), so the page flips it."""
    step = max(1, math.ceil(max(grid.shape) / max_side_px))
    cells = cell_grays(np.ascontiguousarray(grid.data[::step, ::step]))
    ok, png = cv2.imencode(".png", cells, [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise ValueError("map image encoding failed")
    return {
        "png": b64encode(png.tobytes()),
        "width_px": int(cells.shape[1]),
        "height_px": int(cells.shape[0]),
        "pixel_m": float(grid.resolution_m * step),
    }


def planned_path(state: SessionState) -> tuple[list[list[float]], str | None]:
    """The path from the pose to the nearest of the last goals on the session's map, as the
    robot's planner (``POST /v1/plan``) would find it, and why there is none when there is not."""
    last, grid, pose = state.last, state.grid, state.pose
    if last is None or last.action != "goal" or len(last.goals_xy) == 0 or pose is None:
        return [], None
    if grid is None:
        return [[pose[0], pose[1]], last.goals_xy[0].tolist()], "no map: a straight line"
    cfg = state.config
    try:
        path = fmm_plan(
            grid,
            pose[:2],
            last.goals_xy,
            agent_radius_m=cfg.agent_radius_m,
            unknown=cfg.unknown,
        )
    except PlanningError as exc:
        return [], f"{exc.code}: {exc.message}"
    return path.path_xy.tolist(), None


def travelled_m(trail: np.ndarray) -> float:
    """The length of the trail: straight lines between the poses reported, in order."""
    if len(trail) < 2:
        return 0.0
    return float(np.hypot(*np.diff(trail, axis=0).T).sum())


def panorama(state: SessionState) -> dict[str, Any] | None:
    """The newest node: its 12 values and detector scores, and its images' thumbnails (base64
    JPEG, direction 0 first; none when the robot sent values, not images); None before the
    first node."""
    g = state.graph
    node = len(g) - 1
    if node < 0:
        return None
    thumbnails = state.thumbnails if state.thumbnails_node == node else []
    return {
        "node": node,
        "values": g.values[node].tolist(),
        "detections": g.detections[node].tolist(),
        "jpegs": [b64encode(t) for t in thumbnails],
    }


def live_view(
    state: SessionState,
    session_id: str,
    version: str,
    created: float | None = None,
    last_used: float | None = None,
) -> dict[str, Any]:
    """The live view's data of one session (the ``LiveView`` schema), map image included;
    created and last_used: the store's times of the session (Unix seconds), when known."""
    g, cfg = state.graph, state.config
    terms, distances = state.current_terms()
    scores = g.scores(cfg.weights(), distances)
    tips = g.proposal_points(float(np.mean(cfg.distance_range_m)))
    directions = []
    for n in range(len(g)):
        for d in range(DIRECTIONS):
            directions.append(
                {
                    "node": n,
                    "direction": d,
                    "heading_rad": float(g.heading0[n] + d * DIRECTION_STEP_RAD),
                    "open": bool(g.open[n, d]),
                    "score": _finite(scores[n, d]),
                    "value": float(terms["value"][n, d]),
                    "detection": float(terms["detection"][n, d]),
                    "spatial": float(terms["spatial"][n, d]),
                    "distance_m": _finite(distances[n, d]),
                    "tip_xy": tips[n, d].tolist(),
                }
            )
    path, path_note = planned_path(state)
    version_of_map = map_version(state.grid)
    grid = state.grid
    return {
        "session_id": session_id,
        "version": version,
        "status": state.status,
        "category": cfg.category,
        "method": cfg.method,
        "lambdas": list(cfg.lambdas),
        "calls": state.calls,
        "pops": state.pops,
        "travelled_m": travelled_m(state.visited_xy),
        "created": created,
        "last_used": last_used,
        "panorama": panorama(state),
        "heap_size": g.heap_size,
        "nodes": [
            {
                "id": n,
                "xy": g.xy[n].tolist(),
                "heading_rad": float(g.heading0[n]),
                "parent": int(g.parent[n]),
            }
            for n in range(len(g))
        ],
        "edges": [list(map(int, e)) for e in g.edges()],
        "directions": directions,
        "pose": None if state.pose is None else list(state.pose),
        "trail": state.visited_xy.tolist(),
        "goals": [] if state.last is None else state.last.goals_xy.tolist(),
        "path": path,
        "path_note": path_note,
        "last": None if state.last is None else state.last.to_dict(),
        "config": asdict(cfg),
        "map": None
        if grid is None
        else {
            "version": version_of_map,
            "shape": list(grid.shape),
            "resolution_m": grid.resolution_m,
            "origin_xy": list(grid.origin_xy),
            "image": map_image(grid),
        },
    }
