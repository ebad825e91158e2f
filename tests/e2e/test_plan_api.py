"""/v1/plan over a real server, through the client."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from client import ApiError, Client, OccupancyGrid
from service.planning import traversible_mask

RES = 0.05


def open_grid(n: int = 200, origin: tuple[float, float] = (-5.0, -5.0)) -> OccupancyGrid:
    return OccupancyGrid(np.zeros((n, n), np.int8), RES, origin)


def with_walls(grid: OccupancyGrid, *boxes: tuple[float, float, float, float]) -> OccupancyGrid:
    """Occupied axis-aligned boxes (x0, y0, x1, y1) in world metres."""
    data = grid.data.copy()
    for x0, y0, x1, y1 in boxes:
        r0, c0 = grid.world_to_cell(x0, y0)
        r1, c1 = grid.world_to_cell(x1, y1)
        data[max(r0, 0) : r1 + 1, max(c0, 0) : c1 + 1] = 100
    return OccupancyGrid(data, grid.resolution_m, grid.origin_xy)


def dense(path: np.ndarray, step: float = RES / 4) -> np.ndarray:
    pts = [path[0]]
    for a, b in itertools.pairwise(path):
        n = max(math.ceil(np.linalg.norm(b - a) / step), 1)
        pts.extend(a + (b - a) * t for t in np.linspace(0, 1, n + 1)[1:])
    return np.asarray(pts)


@pytest.fixture(scope="module")
def c(base_url: str) -> Client:
    with Client(base_url) as client:
        yield client


@pytest.mark.parametrize("encoding", ["png", "npy"])
@pytest.mark.parametrize("angle_deg", [0, 17, 45, 90, 133, 200, 311])
def test_open_space_distance_is_straight_line(c: Client, encoding: str, angle_deg: float) -> None:
    c.grid_encoding = encoding
    start = (0.013, -0.021)
    length = 3.7
    a = math.radians(angle_deg)
    goal = (start[0] + length * math.cos(a), start[1] + length * math.sin(a))
    result = c.plan(open_grid(), (*start, a), goal)
    assert abs(result.distance_m - length) <= 0.02 * length
    assert result.distance_m >= length - RES
    assert result.next_action == "move_forward"  # facing the goal in the open
    np.testing.assert_allclose(result.path_xy[0], start, atol=1e-9)
    assert np.linalg.norm(result.path_xy[-1] - goal) <= 0.25 + 1e-9
    assert result.planning_ms > 0


def test_path_around_a_wall_never_crosses_an_inflated_cell(c: Client) -> None:
    grid = with_walls(open_grid(), (-0.1, -3.0, 0.1, 3.0))  # a wall with gaps at both ends
    start, goal = (-2.0, 0.0), (2.0, 0.0)
    result = c.plan(grid, start, goal, agent_radius_m=0.2)
    blocked = ~traversible_mask(grid, 0.2, "free")
    for x, y in dense(result.path_xy):
        r, col = grid.world_to_cell(x, y)
        assert not blocked[r, col], f"path point ({x:.3f}, {y:.3f}) in an inflated cell"
    # It must go round the wall's end: longer than the straight 4 m, and its length matches.
    assert result.distance_m > 2 * math.hypot(2.0, 3.2) - 0.1
    length = float(np.linalg.norm(np.diff(result.path_xy, axis=0), axis=1).sum())
    assert length >= result.distance_m - 0.25 - RES
    assert length <= 1.1 * result.distance_m + 2 * RES


def test_multiple_goals_picks_the_nearest(c: Client) -> None:
    result = c.plan(open_grid(), (0.0, 0.0), goals=[(4.0, 0.0), (0.0, -1.5), (3.0, 3.0)])
    assert result.goal_index == 1
    assert abs(result.distance_m - 1.5) < 0.03


def test_unknown_cells_free_or_occupied(c: Client) -> None:
    grid = open_grid()
    data = grid.data.copy()
    data[:, 95:105] = -1  # an unknown band between start and goal
    grid = OccupancyGrid(data, RES, grid.origin_xy)
    assert c.plan(grid, (-2.0, 0.0), (2.0, 0.0), unknown="free").distance_m < 4.1
    with pytest.raises(ApiError) as err:
        c.plan(grid, (-2.0, 0.0), (2.0, 0.0), unknown="occupied")
    assert err.value.code == "NO_VALID_PATH"


def test_reached_gives_stop(c: Client) -> None:
    result = c.plan(open_grid(), (1.0, 1.0, 0.0), (1.1, 1.0))
    assert result.reached and result.next_action == "stop"


@pytest.mark.parametrize(
    ("start", "goal", "code"),
    [
        ((-9.0, 0.0), (1.0, 0.0), "START_OUTSIDE_MAP"),
        ((0.0, 0.0), (1.0, 7.0), "GOAL_OUTSIDE_MAP"),
        ((1.5, 1.5), (-1.0, 0.0), "START_OCCUPIED"),
        ((-1.0, 0.0), (1.5, 1.5), "GOAL_OCCUPIED"),
        ((-1.0, 0.0), (3.5, 3.5), "NO_VALID_PATH"),
    ],
)
def test_planner_failures_are_422_with_nav2_codes(
    c: Client, start: tuple[float, float], goal: tuple[float, float], code: str
) -> None:
    grid = with_walls(
        open_grid(),
        (1.0, 1.0, 2.0, 2.0),  # a solid block
        (3.0, 3.0, 4.5, 3.1),  # a closed box round (3.5, 3.5): four walls
        (3.0, 3.9, 4.5, 4.0),
        (3.0, 3.0, 3.1, 4.0),
        (4.4, 3.0, 4.5, 4.0),
    )
    with pytest.raises(ApiError) as err:
        c.plan(grid, start, goal)
    assert err.value.status == 422
    assert err.value.code == code
    assert err.value.message
