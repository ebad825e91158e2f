"""The session picture: decoded PNGs checked pixel by pixel at world_to_px positions.

Run as a script to write the example picture to /tmp/session_example.png.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time

import cv2
import numpy as np
import pytest

from client.grid import OccupancyGrid
from client.vocabulary import DIRECTIONS
from service.pictures.canvas import world_to_px
from service.pictures.session_map import (
    AGENT_BGR,
    BEST_BGR,
    CLOSED_BGR,
    GOAL_BGR,
    OPEN_BGR,
    POPPED_BGR,
    RAY_MIN_PX,
    SessionPicture,
    picture_view,
    render_session_png,
)

STEP = 2 * math.pi / DIRECTIONS


def decode(png: bytes) -> np.ndarray:
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None and img.ndim == 3
    return img


def pixel(img: np.ndarray, view, xy) -> np.ndarray:
    u, v = np.round(world_to_px(view, xy)).astype(int)
    return img[v, u].astype(int)


def colour_near(img: np.ndarray, view, xy, bgr, radius: int = 2, tol: int = 45) -> bool:
    """Whether some pixel within radius px of the world point has (about) this colour."""
    u, v = np.round(world_to_px(view, xy)).astype(int)
    win = img[v - radius : v + radius + 1, u - radius : u + radius + 1].astype(int)
    return bool((np.abs(win - np.array(bgr)).max(axis=-1) <= tol).any())


def picture(**kw) -> SessionPicture:
    """An empty picture (no map, no nodes) with the given fields replaced."""
    base = SessionPicture(
        grid=None,
        nodes_xy=np.zeros((0, 2)),
        heading0_rad=np.zeros(0),
        scores=np.zeros((0, DIRECTIONS)),
        open=np.zeros((0, DIRECTIONS), bool),
        edges=[],
        pose=None,
        goals_xy=np.zeros((0, 2)),
        popped=None,
    )
    return dataclasses.replace(base, **kw)


def one_node(xy=(5.0, 5.0), heading0=0.3, **kw) -> SessionPicture:
    scores = np.full((1, DIRECTIONS), 0.2)
    scores[0, 2] = 2.0  # the best: 1 m long
    scores[0, 7] = 0.0  # the minimum visible length
    scores[0, 5] = 1.6  # popped last
    scores[0, 9] = 2.8  # popped earlier: long grey ray, not the best since closed
    is_open = np.ones((1, DIRECTIONS), bool)
    is_open[0, [5, 9]] = False
    args = dict(
        grid=free_grid(),
        nodes_xy=np.array([xy]),
        heading0_rad=np.array([heading0]),
        scores=scores,
        open=is_open,
        popped=(0, 5),
    )
    args.update(kw)
    return picture(**args)


def free_grid(shape=(200, 200), res=0.05, origin=(0.0, 0.0)) -> OccupancyGrid:
    return OccupancyGrid.empty(shape, res, origin, fill=0)


def ray_tip(xy, heading, length_m):
    return (xy[0] + length_m * math.cos(heading), xy[1] + length_m * math.sin(heading))


def house_picture() -> SessionPicture:
    """Three rooms explored along a route of 5 nodes; the agent is on its way to the goals."""
    res, ox, oy = 0.05, -3.0, -2.0
    h, w = round(10.0 / res), round(14.0 / res)
    x, y = np.meshgrid(ox + (np.arange(w) + 0.5) * res, oy + (np.arange(h) + 0.5) * res)
    inside = (x > -2) & (x < 10) & (y > -1) & (y < 7)
    t = 0.15
    wall = inside & ((x < -2 + t) | (x > 10 - t) | (y < -1 + t) | (y > 7 - t))
    wall |= inside & (abs(x - 3) < t / 2) & ~((y > 1) & (y < 2))  # room A | B, door at y 1-2
    wall |= inside & (abs(y - 3) < t / 2) & (x > 3) & ~((x > 6.5) & (x < 7.5))  # B / C
    wall |= (x > -0.5) & (x < 0.5) & (y > 4) & (y < 5)  # a table in room A
    nodes = np.array([[0.0, 1.0], [1.8, 1.5], [4.5, 1.5], [7.0, 2.0], [7.0, 4.5]])
    route = np.concatenate([np.linspace(a, b, 15) for a, b in itertools.pairwise(nodes)])
    seen = np.zeros_like(inside)
    for px, py in route:  # the map only knows what was in view along the route
        seen |= (x - px) ** 2 + (y - py) ** 2 < 3.2**2
    data = np.full((h, w), -1, np.int8)
    data[seen & inside] = 0
    data[seen & wall] = 100

    rng = np.random.default_rng(3)
    n = len(nodes)
    scores = rng.uniform(0.2, 1.4, (n, DIRECTIONS))
    heading0 = np.array([0.0, 0.3, -0.2, 0.1, 0.5])
    is_open = np.ones((n, DIRECTIONS), bool)
    for k, d in ((0, 0), (1, 11), (2, 0), (3, 2), (4, 4)):  # each node's way on
        is_open[k, d] = False
    scores[3, 2] = 1.8
    scores[4, 4] = 2.4  # the last pop: up-left into room C
    scores[1, 3] = 2.2  # the best open direction: room A's far corner
    a = heading0[4] + 4 * STEP
    ang = a + np.deg2rad(rng.uniform(-7, 7, 10))
    rad = rng.uniform(1, 2, 10)
    goals = nodes[4] + np.stack([rad * np.cos(ang), rad * np.sin(ang)], -1)
    s = np.linspace(0, 1, len(route))
    route = route + 0.15 * np.stack([np.sin(s * 25), np.cos(s * 19)], -1)
    leg = nodes[4] + np.linspace(0, 0.6, 6)[:, None] * np.array([math.cos(a), math.sin(a)])
    route = np.concatenate([route, leg])
    return SessionPicture(
        grid=OccupancyGrid(data, res, (ox, oy)),
        nodes_xy=nodes,
        heading0_rad=heading0,
        scores=scores,
        open=is_open,
        edges=[(0, 1), (1, 2), (2, 3), (3, 4)],
        pose=(float(leg[-1, 0]), float(leg[-1, 1]), a + 0.1),
        goals_xy=goals,
        popped=(4, 4),
        visited_xy=route,
        title="toilet · vlv · 5 nodes · heap 55",
    )


# --- size and scale -------------------------------------------------------------------------


@pytest.mark.parametrize("max_side", [800, 400])
def test_png_is_valid_and_longer_side_is_max_side(max_side):
    pic = house_picture()
    img = decode(render_session_png(pic, max_side_px=max_side))
    view = picture_view(pic, max_side_px=max_side)
    assert img.shape[:2] == (view.height_px, view.width_px)
    assert abs(max(view.width_px, view.map_height_px) - max_side) <= 2
    assert 0 < view.header_px < 120
    # The 14 x 10 m map keeps its aspect ratio.
    assert view.width_px / view.map_height_px == pytest.approx(1.4, rel=0.01)


def test_tiny_map_is_not_blown_up():
    pic = picture(grid=free_grid(shape=(10, 10)))  # 0.5 m square
    view = picture_view(pic)
    assert view.width_px <= 120
    assert decode(render_session_png(pic)).shape[1] == view.width_px


def test_pixels_per_m_overrides_the_scale():
    pic = picture(grid=free_grid(shape=(200, 100)))  # 5 m wide, 10 m tall
    view = picture_view(pic, pixels_per_m=30.0)
    assert (view.width_px, view.map_height_px) == (150, 300)
    assert decode(render_session_png(pic, pixels_per_m=30.0)).shape[:2] == (view.height_px, 150)


def test_world_to_px_corners():
    pic = picture(grid=free_grid(shape=(100, 200), res=0.1, origin=(-4.0, 2.0)))
    view = picture_view(pic, max_side_px=400)  # 20 x 10 m -> 20 px per metre
    assert view.pixels_per_m == pytest.approx(20.0)
    top_left = world_to_px(view, (-4.0, 12.0))
    assert top_left == pytest.approx((-0.5, view.header_px - 0.5))
    bottom_right = world_to_px(view, (16.0, 2.0))
    assert bottom_right == pytest.approx((399.5, view.header_px + 199.5))


# --- the map --------------------------------------------------------------------------------


def test_cells_are_light_dark_grey_and_y_points_up():
    res, origin = 0.1, (2.0, -3.0)  # non-zero origin
    data = np.full((100, 100), -1, np.int8)
    data[10:40, 10:40] = 0  # free, low y
    data[80:90, 45:55] = 100  # occupied, high y
    data[50:60, 70:80] = 40  # an uncertain value reads as unknown
    grid = OccupancyGrid(data, res, origin)
    pic = picture(grid=grid)
    img = decode(render_session_png(pic, max_side_px=500))
    view = picture_view(pic, max_side_px=500)

    def cell_xy(i, j):
        return grid.cell_to_world(i, j)

    wall = pixel(img, view, cell_xy(84, 49))
    assert wall.max() < 70
    assert pixel(img, view, cell_xy(24, 24)).min() > 215
    for i, j in ((60, 20), (54, 74)):
        assert 140 <= pixel(img, view, cell_xy(i, j)).mean() <= 200
    # +y up: the high-y wall is in the upper half of the map; its mirror row is not dark.
    v_wall = world_to_px(view, cell_xy(84, 49))[1]
    assert v_wall < view.header_px + view.map_height_px / 2
    assert pixel(img, view, cell_xy(100 - 1 - 84, 49)).max() > 120
    # Grey everywhere: the map itself is drawn in neutral tones.
    block = img[view.header_px :].astype(int)
    assert (np.abs(block[..., 0] - block[..., 2]) <= 2).mean() > 0.99


def test_things_off_the_map_widen_the_view():
    grid = free_grid(shape=(40, 40), res=0.1)  # 4 x 4 m at the origin
    pic = picture(grid=grid, pose=(7.0, -2.0, 0.0))
    view = picture_view(pic)
    assert view.x_max_m > 7.0 and view.y_min_m < -2.0
    img = decode(render_session_png(pic))
    assert colour_near(img, view, (7.0 - 0.0, -2.0), AGENT_BGR, radius=20)
    assert pixel(img, view, (2.3, 2.3)).min() > 215  # the map is still where it was


# --- the graph ------------------------------------------------------------------------------


@pytest.mark.parametrize("heading0", [0.3, -2.0])
def test_node_dot_and_best_ray_tip(heading0):
    node = (5.0, 5.0)
    pic = one_node(node, heading0)
    view = picture_view(pic)
    img = decode(render_session_png(pic))
    u, v = np.round(world_to_px(view, node)).astype(int)
    dot = img[v - 3 : v + 4, u - 3 : u + 4].max(axis=-1)
    assert (dot < 60).mean() > 0.4  # black dot (its white index sits inside)
    best_heading = heading0 + 2 * STEP
    tip = ray_tip(node, best_heading, 1.0)  # score 2.0 at 0.5 m per unit
    assert colour_near(img, view, tip, BEST_BGR)
    assert colour_near(img, view, ray_tip(node, best_heading, 0.5), BEST_BGR, radius=1)
    # Nothing is drawn past the tip's disc.
    assert pixel(img, view, ray_tip(node, best_heading, 1.4)).min() > 215


def test_open_rays_have_length_by_score_and_a_minimum():
    node = (5.0, 5.0)
    pic = one_node(node, 0.0)
    view = picture_view(pic)
    img = decode(render_session_png(pic))
    u, v = world_to_px(view, node)

    def open_between(heading, d0_px, d1_px):
        """Distances (px) along a heading where the ray's open colour shows."""
        hits = []
        for d in np.arange(d0_px, d1_px, 0.5):
            p = img[round(v - d * math.sin(heading)), round(u + d * math.cos(heading))]
            if np.abs(p.astype(int) - np.array(OPEN_BGR)).max() <= 45:
                hits.append(d)
        return hits

    # Score 0 (direction 7) is drawn just clear of the node's dot.
    short = open_between(7 * STEP, 0, 60)
    assert short and RAY_MIN_PX <= max(short) <= 30
    # Score 0.2 scales to 0.1 m, below the minimum: as long as score 0.
    assert max(open_between(1 * STEP, 0, 60)) == pytest.approx(max(short), abs=1.0)
    # Nothing drawn between the rays.
    assert not open_between(6.5 * STEP, 16, 60)


def test_popped_and_closed_rays():
    node = (5.0, 5.0)
    pic = one_node(node, 0.3)
    view = picture_view(pic)
    img = decode(render_session_png(pic))
    popped_tip = ray_tip(node, 0.3 + 5 * STEP, 0.8)
    assert colour_near(img, view, popped_tip, POPPED_BGR)
    assert not colour_near(img, view, popped_tip, BEST_BGR, radius=3)
    # Direction 9 was popped before: a grey ray of 1.4 m, not the best despite its score.
    closed_mid = ray_tip(node, 0.3 + 9 * STEP, 0.7)
    assert colour_near(img, view, closed_mid, CLOSED_BGR, radius=1, tol=30)
    assert not colour_near(img, view, ray_tip(node, 0.3 + 9 * STEP, 1.4), BEST_BGR, radius=4)


def test_edges_join_node_centres():
    nodes = np.array([[2.0, 2.0], [6.0, 2.0]])
    pic = picture(
        grid=free_grid(),
        nodes_xy=nodes,
        heading0_rad=np.zeros(2),
        scores=np.zeros((2, DIRECTIONS)),
        open=np.zeros((2, DIRECTIONS), bool),
        edges=[(0, 1)],
    )
    view = picture_view(pic)
    img = decode(render_session_png(pic))
    assert pixel(img, view, (4.0, 2.0)).max() < 140  # the edge's middle
    assert pixel(img, view, (4.3, 3.3)).min() > 215


@pytest.mark.parametrize("heading", [0.0, math.pi / 2])
def test_agent_is_a_hollow_circle_with_a_heading_arrow(heading):
    pose = (3.0, 4.0, heading)
    pic = picture(grid=free_grid(), pose=pose)
    view = picture_view(pic)
    img = decode(render_session_png(pic))
    u, v = np.round(world_to_px(view, pose[:2])).astype(int)

    def first_agent_px(du, dv):
        for d in range(1, 40):
            p = img[v + d * dv, u + d * du].astype(int)
            if np.abs(p - np.array(AGENT_BGR)).max() <= 45:
                return d
        return None

    fwd = (round(math.cos(heading)), -round(math.sin(heading)))  # image v grows downwards
    back = (-fwd[0], -fwd[1])
    side = (fwd[1], -fwd[0])
    other = (-side[0], -side[1])
    radii = [first_agent_px(*d) for d in (back, side, other)]
    assert None not in radii and min(radii) >= 5 and max(radii) - min(radii) <= 2
    r = radii[0]
    assert np.abs(img[v, u].astype(int) - np.array(AGENT_BGR)).max() > 45  # hollow
    # The arrow leaves the circle forwards, not backwards.
    ahead = img[v + (r + 6) * fwd[1], u + (r + 6) * fwd[0]].astype(int)
    behind = img[v + (r + 6) * back[1], u + (r + 6) * back[0]].astype(int)
    assert np.abs(ahead - np.array(AGENT_BGR)).max() <= 45
    assert behind.min() > 215


def test_goals_and_trail():
    goals = np.array([[2.0, 2.0], [3.0, 6.0], [7.5, 1.5]])
    trail = np.array([[1.0, 8.0], [5.0, 8.0], [5.0, 9.0]])
    pic = picture(grid=free_grid(), goals_xy=goals, visited_xy=trail)
    view = picture_view(pic)
    img = decode(render_session_png(pic))
    for g in goals:
        assert colour_near(img, view, g, GOAL_BGR, radius=1)
    trail_px = pixel(img, view, (3.0, 8.0))
    assert trail_px.min() < 245 and np.ptp(trail_px) > 20  # a faint colour, not grey


# --- degenerate pictures --------------------------------------------------------------------


def test_no_map_frames_the_content_on_white():
    nodes = np.array([[10.0, -5.0], [12.0, -4.0]])
    pic = one_node(grid=None)
    pic = dataclasses.replace(
        pic,
        nodes_xy=nodes,
        heading0_rad=np.zeros(2),
        scores=np.ones((2, DIRECTIONS)),
        open=np.ones((2, DIRECTIONS), bool),
        popped=None,
        pose=(11.0, -4.5, 1.0),
        goals_xy=np.array([[13.0, -3.0]]),
    )
    view = picture_view(pic)
    assert view.x_min_m <= 10.0 - 2.0 and view.x_max_m >= 13.0 + 2.0
    assert view.y_min_m <= -5.0 - 2.0 and view.y_max_m >= -3.0 + 2.0
    img = decode(render_session_png(pic))
    assert colour_near(img, view, (13.0, -3.0), GOAL_BGR, radius=1)
    corner = img[view.header_px + 3, view.width_px - 4]
    assert corner.min() > 225  # white canvas (maybe under a faint grid line)


def test_empty_pictures_render():
    for pic in (
        picture(),
        picture(grid=free_grid(origin=(-3.0, 7.0))),
        picture(nodes_xy=np.empty(0), heading0_rad=[], scores=np.empty(0), open=[]),
    ):
        view = picture_view(pic)
        img = decode(render_session_png(pic))
        assert img.shape[:2] == (view.height_px, view.width_px)


def test_title_with_non_ascii_text():
    pic = picture(title="toilette · vlv · étagère — 7 nodes")
    assert decode(render_session_png(pic)).shape[0] > 0


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"nodes_xy": np.zeros((1, 3))}, "nodes_xy"),
        ({"heading0_rad": np.zeros(2)}, "heading0_rad"),
        ({"scores": np.zeros((1, 11))}, "scores"),
        ({"open": np.zeros((2, DIRECTIONS), bool)}, "open"),
        ({"goals_xy": np.zeros((3, 3))}, "goals_xy"),
        ({"visited_xy": np.zeros(5)}, "visited_xy"),
        ({"edges": [(0, 1)]}, "edges"),
        ({"edges": [(0, 0, 0)]}, "edges"),
        ({"popped": (0, 12)}, "popped"),
        ({"popped": (1, 0)}, "popped"),
        ({"pose": (1.0, 2.0)}, "pose"),
        ({"pose": (1.0, math.nan, 0.0)}, "pose"),
        ({"scores": np.full((1, DIRECTIONS), np.nan)}, "finite"),
    ],
)
def test_invalid_pictures_raise(change, message):
    pic = dataclasses.replace(one_node(), **change)
    with pytest.raises(ValueError, match=message):
        render_session_png(pic)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"pixels_per_m": 0.0}, "pixels_per_m"),
        ({"pixels_per_m": 5000.0}, "pixels_per_m"),
        ({"max_side_px": 10}, "max_side_px"),
    ],
)
def test_invalid_scale_raises(kw, message):
    with pytest.raises(ValueError, match=message):
        render_session_png(one_node(), **kw)


# --- speed and the example ------------------------------------------------------------------


def busy_picture(n: int = 20) -> SessionPicture:
    rng = np.random.default_rng(0)
    data = np.full((480, 480), -1, np.int8)
    data[100:380, 100:380] = 0
    data[100:104, 100:380] = 100
    data[200:380, 240:244] = 100
    return SessionPicture(
        grid=OccupancyGrid(data, 0.05, (-12.0, -12.0)),
        nodes_xy=rng.uniform(-6, 6, (n, 2)),
        heading0_rad=rng.uniform(0, 2 * math.pi, n),
        scores=rng.uniform(0, 3, (n, DIRECTIONS)),
        open=rng.random((n, DIRECTIONS)) > 0.3,
        edges=[(i, i + 1) for i in range(n - 1)],
        pose=(0.0, 0.0, 1.0),
        goals_xy=rng.uniform(-2, 2, (100, 2)),
        popped=(3, 4),
        visited_xy=np.cumsum(rng.normal(0, 0.1, (300, 2)), axis=0),
        title="toilet · vlv · 20 nodes · heap 170",
    )


def test_render_is_fast_enough_to_serve():
    pic = busy_picture()
    render_session_png(pic)
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        render_session_png(pic)
        times.append(time.perf_counter() - t0)
    # The budget is 30 ms on a 2-core box; the bound here only catches gross regressions.
    assert min(times) < 0.15


def test_example_picture(tmp_path):
    out = tmp_path / "session_example.png"
    out.write_bytes(render_session_png(house_picture()))
    img = cv2.imread(str(out))
    assert img is not None and img.shape[1] == 800


if __name__ == "__main__":
    with open("/tmp/session_example.png", "wb") as f:
        f.write(render_session_png(house_picture()))
    print("wrote /tmp/session_example.png")
