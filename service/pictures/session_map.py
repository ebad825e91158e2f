"""The picture of a session: its occupancy map with the high-level policy's graph drawn on it.

Drawn like the seed's Figure S1: black dots are the semantic-reasoning nodes, blue rays with a
disc at the tip are their open directions (length and disc size show the score), the hollow
circle is the agent. World +y points up in the picture. Pure numpy + cv2; colours are BGR.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from client.grid import OccupancyGrid
from client.vocabulary import DIRECTION_STEP_RAD, DIRECTIONS
from service.pictures.canvas import (
    FONT,
    LABEL_SCALE,
    ONE,
    SHIFT,
    PictureView,
    draw_map_border,
    draw_scale_bar,
    fixed_point,
    map_gray,
    world_to_px,
)
from service.pictures.session_legend import (
    AGENT_BGR,
    BEST_BGR,
    CLOSED_BGR,
    EDGE_BGR,
    GOAL_BGR,
    NODE_BGR,
    OPEN_BGR,
    POPPED_BGR,
    TRAIL_BGR,
    draw_header,
    header_height,
)
from service.policy import SessionState

RAY_M_PER_SCORE = 0.5
RAY_MAX_M = 1.5
RAY_MIN_PX = 6.0  # beyond the node's dot: a zero score still shows its direction
AGENT_REACH_M = 0.6  # the heading arrow's length; also how far the agent's glyph reaches

MAX_PIXELS_PER_M = 200.0  # a tiny map is not blown up past 1 cm per pixel
MAX_SIDE_PX = 8192  # guards pixels_per_m overrides from building an enormous picture
NO_MAP_MARGIN_M = 2.0
CONTENT_MARGIN_M = 0.3  # slack kept around things drawn outside the map


@dataclass(frozen=True)
class SessionPicture:
    """Everything the picture shows, in world metres and radians.

    grid: the session's current map, or None before any map.
    nodes_xy: (N, 2) node positions. heading0_rad: (N,) world heading of each node's direction 0
    (CCW from +x); direction i faces heading0 + i * 2pi/12. scores: (N, 12) f_comb of each
    direction. open: (N, 12) bool, direction still in the heap. edges: (parent, child) node
    indices. pose: agent (x, y, heading_rad) or None. goals_xy: (K, 2) the last short-term goals.
    popped: (node, direction) of the last pop or None. visited_xy: (M, 2) reported poses or None.
    """

    grid: OccupancyGrid | None
    nodes_xy: np.ndarray
    heading0_rad: np.ndarray
    scores: np.ndarray
    open: np.ndarray
    edges: Sequence[tuple[int, int]]
    pose: tuple[float, float, float] | None
    goals_xy: np.ndarray
    popped: tuple[int, int] | None
    visited_xy: np.ndarray | None = None
    title: str = ""


# --- validation ------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Checked:
    nodes: np.ndarray  # (N, 2)
    heading0: np.ndarray  # (N,)
    scores: np.ndarray  # (N, 12)
    open: np.ndarray  # (N, 12) bool
    edges: np.ndarray  # (E, 2) int
    pose: tuple[float, float, float] | None
    goals: np.ndarray  # (K, 2)
    popped: tuple[int, int] | None
    visited: np.ndarray  # (M, 2)


def _points(name: str, a: np.ndarray | None) -> np.ndarray:
    arr = np.zeros((0, 2)) if a is None else np.asarray(a, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 2))
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (K, 2), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite")
    return arr


def _check(p: SessionPicture) -> _Checked:
    nodes = _points("nodes_xy", p.nodes_xy)
    n = len(nodes)
    heading0 = np.asarray(p.heading0_rad, dtype=np.float64)
    if heading0.size == 0 and n == 0:
        heading0 = heading0.reshape(0)
    if heading0.shape != (n,):
        raise ValueError(
            f"heading0_rad must have shape ({n},) to match nodes_xy, got {heading0.shape}"
        )
    grids = {}
    for name, a in (("scores", p.scores), ("open", p.open)):
        arr = np.asarray(a)
        if arr.size == 0 and n == 0:
            arr = arr.reshape(0, DIRECTIONS)
        if arr.shape != (n, DIRECTIONS):
            raise ValueError(
                f"{name} must have shape ({n}, {DIRECTIONS}) to match nodes_xy, got {arr.shape}"
            )
        grids[name] = arr
    scores = grids["scores"].astype(np.float64)
    if not (np.isfinite(scores).all() and np.isfinite(heading0).all()):
        raise ValueError("scores and heading0_rad must be finite")
    is_open = grids["open"].astype(bool)

    pairs = [tuple(e) for e in p.edges]
    if any(len(e) != 2 for e in pairs):
        raise ValueError(f"edges must be (parent, child) pairs, got {pairs}")
    edges = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if edges.size and (edges.min() < 0 or edges.max() >= n):
        raise ValueError(f"edges must index nodes 0..{n - 1}, got {edges.tolist()}")

    pose = None
    if p.pose is not None:
        if len(p.pose) != 3 or not all(math.isfinite(float(v)) for v in p.pose):
            raise ValueError(f"pose must be three finite numbers (x, y, heading), got {p.pose}")
        pose = (float(p.pose[0]), float(p.pose[1]), float(p.pose[2]))

    popped = None
    if p.popped is not None:
        if len(p.popped) != 2:
            raise ValueError(f"popped must be (node, direction), got {p.popped}")
        node, direction = int(p.popped[0]), int(p.popped[1])
        if not (0 <= node < n and 0 <= direction < DIRECTIONS):
            raise ValueError(
                f"popped must be a (node < {n}, direction < {DIRECTIONS}) pair, got {p.popped}"
            )
        popped = (node, direction)

    return _Checked(
        nodes=nodes,
        heading0=heading0,
        scores=scores,
        open=is_open,
        edges=edges,
        pose=pose,
        goals=_points("goals_xy", p.goals_xy),
        popped=popped,
        visited=_points("visited_xy", p.visited_xy),
    )


# --- geometry ---------------------------------------------------------------------------------


def _ray_length_m(scores: np.ndarray) -> np.ndarray:
    return np.clip(scores * RAY_M_PER_SCORE, 0.0, RAY_MAX_M)


def _ray_angles(c: _Checked) -> np.ndarray:
    """(N, 12) world heading of every direction."""
    return c.heading0[:, None] + np.arange(DIRECTIONS)[None, :] * DIRECTION_STEP_RAD


def _content_points(c: _Checked) -> np.ndarray:
    """(P, 2) world points the picture must contain: nodes, ray tips, agent, goals, trail."""
    parts = [c.nodes, c.goals, c.visited]
    if len(c.nodes):
        ang = _ray_angles(c)
        length = _ray_length_m(c.scores)
        tips = c.nodes[:, None, :] + length[..., None] * np.stack([np.cos(ang), np.sin(ang)], -1)
        parts.append(tips.reshape(-1, 2))
    if c.pose is not None:
        x, y, _ = c.pose
        r = AGENT_REACH_M
        parts.append(np.array([[x - r, y - r], [x + r, y + r]]))
    return np.concatenate(parts, axis=0)


def _bounds(c: _Checked, grid: OccupancyGrid | None) -> tuple[float, float, float, float]:
    """World (x0, y0, x1, y1) the map area covers."""
    pts = _content_points(c)
    if grid is None:
        if len(pts) == 0:
            return (-NO_MAP_MARGIN_M, -NO_MAP_MARGIN_M, NO_MAP_MARGIN_M, NO_MAP_MARGIN_M)
        lo = pts.min(axis=0) - NO_MAP_MARGIN_M
        hi = pts.max(axis=0) + NO_MAP_MARGIN_M
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
    h, w = grid.shape
    ox, oy = grid.origin_xy
    x0, y0 = ox, oy
    x1, y1 = ox + w * grid.resolution_m, oy + h * grid.resolution_m
    if len(pts):
        # Things off the map (a pose before the map grew) still belong in the picture.
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        if lo[0] < x0:
            x0 = float(lo[0]) - CONTENT_MARGIN_M
        if lo[1] < y0:
            y0 = float(lo[1]) - CONTENT_MARGIN_M
        if hi[0] > x1:
            x1 = float(hi[0]) + CONTENT_MARGIN_M
        if hi[1] > y1:
            y1 = float(hi[1]) + CONTENT_MARGIN_M
    return (x0, y0, x1, y1)


def picture_view(
    picture: SessionPicture, *, max_side_px: int = 800, pixels_per_m: float | None = None
) -> PictureView:
    """The world -> pixel mapping render_session_png uses for this picture.

    max_side_px: the map area's longer side in pixels (when pixels_per_m is None); the scale is
    capped at MAX_PIXELS_PER_M so a tiny map stays small. pixels_per_m overrides the scale.
    """
    return _view(picture, _check(picture), max_side_px, pixels_per_m)


def _view(
    picture: SessionPicture, c: _Checked, max_side_px: int, pixels_per_m: float | None
) -> PictureView:
    if not (isinstance(max_side_px, int) and max_side_px >= 64):
        raise ValueError(f"max_side_px must be an int >= 64, got {max_side_px!r}")
    x0, y0, x1, y1 = _bounds(c, picture.grid)
    if pixels_per_m is None:
        ppm = min(max_side_px / max(x1 - x0, y1 - y0), MAX_PIXELS_PER_M)
    else:
        ppm = float(pixels_per_m)
        if not (math.isfinite(ppm) and ppm > 0):
            raise ValueError(f"pixels_per_m must be finite and > 0, got {pixels_per_m!r}")
    width = max(1, round((x1 - x0) * ppm))
    height = max(1, round((y1 - y0) * ppm))
    if max(width, height) > MAX_SIDE_PX:
        raise ValueError(
            f"picture would be {width}x{height} px (limit {MAX_SIDE_PX}); lower pixels_per_m"
        )
    return PictureView(x0, y1, ppm, width, height, header_height(width))


# --- drawing ----------------------------------------------------------------------------------


def _disc_radius_px(score: float, ui: float) -> float:
    """Tip disc radius: grows with the score, as Figure S1's blue node size does."""
    return ui * (2.0 + 2.0 * min(max(score, 0.0), 3.0))


def _draw_rays(img: np.ndarray, c: _Checked, view: PictureView, ui: float) -> None:
    n = len(c.nodes)
    if n == 0:
        return
    ppm = view.pixels_per_m
    ang = _ray_angles(c)
    # A short ray still has to clear the node's dot to show which way it points.
    min_px = _node_radius_px(view, ui, n) + RAY_MIN_PX * ui
    length_px = np.maximum(_ray_length_m(c.scores) * ppm, min_px)
    base = world_to_px(view, c.nodes)  # (N, 2)
    # Image v grows downwards, so a world heading a has pixel direction (cos a, -sin a).
    tips = base[:, None, :] + length_px[..., None] * np.stack([np.cos(ang), -np.sin(ang)], -1)
    aa = cv2.LINE_AA
    thin = max(1, round(ui))

    best = None
    if c.open.any():
        masked = np.where(c.open, c.scores, -np.inf)
        best = np.unravel_index(int(np.argmax(masked)), masked.shape)
        best = (int(best[0]), int(best[1]))

    closed = np.argwhere(~c.open)
    for i, d in closed:
        if (int(i), int(d)) != c.popped:
            cv2.line(
                img, fixed_point(base[i]), fixed_point(tips[i, d]), CLOSED_BGR, thin, aa, SHIFT
            )
            cv2.circle(
                img, fixed_point(tips[i, d]), round(1.5 * ui * ONE), CLOSED_BGR, -1, aa, SHIFT
            )

    # Low scores first, so the more promising discs lie on top where they overlap.
    opened = np.argwhere(c.open)
    order = np.argsort(c.scores[c.open], kind="stable")
    for i, d in opened[order]:
        i, d = int(i), int(d)
        if (i, d) == best:
            continue
        tip = fixed_point(tips[i, d])
        r = round(_disc_radius_px(c.scores[i, d], ui) * ONE)
        cv2.line(img, fixed_point(base[i]), tip, OPEN_BGR, thin + 1, aa, SHIFT)
        cv2.circle(img, tip, r, OPEN_BGR, -1, aa, SHIFT)
        cv2.circle(img, tip, r, (255, 255, 255), 1, aa, SHIFT)

    for key, color in ((best, BEST_BGR), (c.popped, POPPED_BGR)):
        if key is None:
            continue
        i, d = key
        tip = fixed_point(tips[i, d])
        r = _disc_radius_px(c.scores[i, d], ui) + 1.5 * ui
        cv2.line(img, fixed_point(base[i]), tip, color, thin + 2, aa, SHIFT)
        cv2.circle(img, tip, round(r * ONE), color, -1, aa, SHIFT)
        cv2.circle(img, tip, round((r + 1) * ONE), (255, 255, 255), 1, aa, SHIFT)


def _node_radius_px(view: PictureView, ui: float, n: int) -> float:
    """Radius of every node's dot: at least wide enough for the longest index inside it."""
    tw = cv2.getTextSize(str(max(n - 1, 0)), FONT, LABEL_SCALE, 1)[0][0]
    return max(max(4.0, min(0.1 * view.pixels_per_m, 8.0)) * ui, tw / 2 + 2.5)


def _draw_nodes(img: np.ndarray, c: _Checked, view: PictureView, ui: float) -> None:
    px = world_to_px(view, c.nodes)
    r = _node_radius_px(view, ui, len(c.nodes))
    aa = cv2.LINE_AA
    for k, uv in enumerate(px):
        label = str(k)
        (tw, th), _ = cv2.getTextSize(label, FONT, LABEL_SCALE, 1)
        cv2.circle(img, fixed_point(uv), round((r + 1.5) * ONE), (255, 255, 255), -1, aa, SHIFT)
        cv2.circle(img, fixed_point(uv), round(r * ONE), NODE_BGR, -1, aa, SHIFT)
        # The index sits inside the dot in white, so labels never clutter the rays.
        org = (round(uv[0] - tw / 2), round(uv[1] + th / 2))
        cv2.putText(img, label, org, FONT, LABEL_SCALE, (255, 255, 255), 1, aa)


def _draw_edges(img: np.ndarray, c: _Checked, view: PictureView, ui: float) -> None:
    px = world_to_px(view, c.nodes)
    for a, b in c.edges:
        cv2.line(
            img,
            fixed_point(px[a]),
            fixed_point(px[b]),
            EDGE_BGR,
            max(2, round(2 * ui)),
            cv2.LINE_AA,
            SHIFT,
        )


def _agent_radius_px(view: PictureView, ui: float) -> float:
    return max(8.0 * ui, min(0.2 * view.pixels_per_m, 16.0))


def _draw_agent(img: np.ndarray, pose: tuple[float, float, float], view: PictureView, ui: float):
    x, y, th = pose
    uv = world_to_px(view, (x, y))
    r = _agent_radius_px(view, ui)
    reach = max(AGENT_REACH_M * view.pixels_per_m, r + 10 * ui)
    tip = uv + reach * np.array([math.cos(th), -math.sin(th)])
    start = uv + r * np.array([math.cos(th), -math.sin(th)])
    width = max(2, round(2 * ui))
    cv2.circle(img, fixed_point(uv), round((r + 1.5) * ONE), (255, 255, 255), 2, cv2.LINE_AA, SHIFT)
    cv2.circle(img, fixed_point(uv), round(r * ONE), AGENT_BGR, width, cv2.LINE_AA, SHIFT)
    tip_len = min(0.5, 8 * ui / max(reach - r, 1.0))
    cv2.arrowedLine(
        img,
        fixed_point(start),
        fixed_point(tip),
        AGENT_BGR,
        width,
        cv2.LINE_AA,
        SHIFT,
        tipLength=tip_len,
    )


def _draw_goals(img: np.ndarray, goals: np.ndarray, view: PictureView, ui: float) -> None:
    px = world_to_px(view, goals)
    r = 3.0 * ui
    # Reversed so the first goal (the one the low-level policy pursues) lies on top.
    for k in range(len(px) - 1, -1, -1):
        p = fixed_point(px[k])
        cv2.circle(img, p, round((r + 1) * ONE), (255, 255, 255), -1, cv2.LINE_AA, SHIFT)
        cv2.circle(img, p, round(r * ONE), GOAL_BGR, -1, cv2.LINE_AA, SHIFT)
    if len(px):
        ring = round((r + 4 * ui) * ONE)
        cv2.circle(
            img, fixed_point(px[0]), ring, GOAL_BGR, max(1, round(1.5 * ui)), cv2.LINE_AA, SHIFT
        )


def _draw_trail(img: np.ndarray, visited: np.ndarray, view: PictureView, ui: float) -> None:
    if len(visited) < 2:
        return
    pts = np.round(world_to_px(view, visited) * ONE).astype(np.int32).reshape(-1, 1, 2)
    cv2.polylines(img, [pts], False, TRAIL_BGR, max(2, round(2 * ui)), cv2.LINE_AA, SHIFT)


def render_session_image(
    picture: SessionPicture, *, max_side_px: int = 800, pixels_per_m: float | None = None
) -> np.ndarray:
    """The session picture as a BGR image.

    Returns (view.height_px, view.width_px, 3) uint8, view = picture_view(picture, ...).
    """
    c = _check(picture)
    view = _view(picture, c, max_side_px, pixels_per_m)
    # One grey page widened to BGR by cv2: much faster than a numpy broadcast into 3 channels.
    gray = np.empty((view.height_px, view.width_px), np.uint8)
    gray[view.header_px :] = map_gray(picture.grid, view)
    img = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    # Glyphs grow a little on large pictures so they stay legible next to long rays.
    ui = float(np.clip(view.pixels_per_m / 40.0, 1.0, 1.5))
    if picture.grid is not None:
        draw_map_border(img, picture.grid, view)
    _draw_trail(img, c.visited, view, ui)
    _draw_edges(img, c, view, ui)
    _draw_rays(img, c, view, ui)
    _draw_nodes(img, c, view, ui)
    _draw_goals(img, c.goals, view, ui)
    if c.pose is not None:
        _draw_agent(img, c.pose, view, ui)
    draw_scale_bar(img, view)
    draw_header(img, picture.title, view)
    return img


def render_session_png(
    picture: SessionPicture, *, max_side_px: int = 800, pixels_per_m: float | None = None
) -> bytes:
    """PNG bytes of the map with the graph drawn on it.

    max_side_px: the map area's longer side in pixels (the title/legend band adds rows above);
    pixels_per_m: overrides the scale. Raises ValueError on malformed picture fields.
    """
    img = render_session_image(picture, max_side_px=max_side_px, pixels_per_m=pixels_per_m)
    # The "up" filter with run-length zlib is the fastest here (3-7 ms for 800 px) and small.
    params = [
        cv2.IMWRITE_PNG_COMPRESSION,
        1,
        cv2.IMWRITE_PNG_STRATEGY,
        cv2.IMWRITE_PNG_STRATEGY_RLE,
        cv2.IMWRITE_PNG_FILTER,
        cv2.IMWRITE_PNG_FILTER_UP,
    ]
    ok, buf = cv2.imencode(".png", img, params)
    if not ok:  # pragma: no cover - cv2 only fails here on out-of-memory
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def session_picture(state: SessionState) -> SessionPicture:
    """What the picture of a session shows: its map, graph, scores, pose and last goals."""
    g, cfg, last = state.graph, state.config, state.last
    scores = state.current_scores()
    popped = None
    if last is not None and last.action == "goal":
        popped = (last.node, last.direction)
    return SessionPicture(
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
