"""Tests of the FMM planner: distances, paths, errors and next actions on small synthetic maps."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from client.grid import OccupancyGrid
from client.vocabulary import ACTIONS
from service.planning import (
    PlanningError,
    descend,
    distance_field,
    next_action,
    plan,
    sample_field,
    segment_is_traversible,
    traversible_mask,
)

RES = 0.05


def make_grid(
    size_m: tuple[float, float] = (6.0, 6.0),
    walls: tuple[tuple[float, float, float, float], ...] = (),
    unknown: tuple[tuple[float, float, float, float], ...] = (),
    origin_xy: tuple[float, float] = (0.0, 0.0),
) -> OccupancyGrid:
    """A free grid of size_m (x, y) metres with walls and unknown patches as world rectangles.

    Each rectangle is (x_min, y_min, x_max, y_max) in metres relative to the origin; it fills
    the cells whose centres lie inside it.
    """
    w, h = round(size_m[0] / RES), round(size_m[1] / RES)
    data = np.zeros((h, w), dtype=np.int8)
    xs = (np.arange(w) + 0.5) * RES
    ys = (np.arange(h) + 0.5) * RES
    for rects, value in ((unknown, -1), (walls, 100)):
        for x_min, y_min, x_max, y_max in rects:
            rows = (ys >= y_min) & (ys <= y_max)
            cols = (xs >= x_min) & (xs <= x_max)
            data[np.ix_(rows, cols)] = value
    return OccupancyGrid(data, RES, origin_xy)


def path_length(path_xy: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path_xy, axis=0), axis=1).sum())


def assert_path_clear(
    grid: OccupancyGrid, path_xy: np.ndarray, agent_radius_m: float = 0.1
) -> None:
    """Every point of every segment (sampled every 1/50 cell) lies on a traversible cell."""
    traversible = traversible_mask(grid, agent_radius_m)
    for a, b in itertools.pairwise(path_xy):
        n = max(int(np.linalg.norm(b - a) / RES * 50), 2)
        t = np.linspace(0.0, 1.0, n)[:, None]
        xy = a + t * (b - a)
        rows = np.floor((xy[:, 1] - grid.origin_xy[1]) / RES).astype(int)
        cols = np.floor((xy[:, 0] - grid.origin_xy[0]) / RES).astype(int)
        assert traversible[rows, cols].all(), f"segment {a} -> {b} crosses a blocked cell"


def test_open_space_distance_matches_straight_line() -> None:
    # One field per sub-cell goal offset, sampled at many starts over angles and distances.
    rng = np.random.default_rng(0)
    traversible = np.ones((240, 240), dtype=bool)
    worst_rel = worst_short = 0.0
    for _ in range(6):
        goal = np.array([120.0, 120.0]) + rng.uniform(-0.5, 0.5, 2)
        field = distance_field(traversible, goal[None], RES)
        for angle in np.radians(np.arange(0.0, 360.0, 7.5)):
            for dist_m in (1.0, 2.0, 3.5, 5.5):
                offset = rng.uniform(-0.5, 0.5, 2)
                start = goal + dist_m / RES * np.array([math.sin(angle), math.cos(angle)]) + offset
                true = math.dist(start, goal) * RES
                got = sample_field(field, tuple(start))
                worst_rel = max(worst_rel, abs(got - true) / true)
                worst_short = max(worst_short, true - got)
    assert worst_rel < 0.02
    assert worst_short < RES


def test_open_space_plan_distance_long_range_and_offset_origin() -> None:
    # Across most of the grid, through plan() and a grid whose origin is not zero.
    grid = make_grid((12.0, 12.0), origin_xy=(-3.2, 7.1))
    rng = np.random.default_rng(1)
    goal = (-3.2 + 0.5 + rng.uniform(0, RES), 7.1 + 0.5 + rng.uniform(0, RES))
    for angle in np.radians([0.0, 11.0, 30.0, 45.0, 63.0, 90.0]):
        for dist_m in (1.0, 6.0, 11.0):
            start = (goal[0] + dist_m * math.cos(angle), goal[1] + dist_m * math.sin(angle))
            if not grid.contains(*start):
                continue
            result = plan(grid, start, [goal], goal_tolerance_m=0.0)
            true = math.dist(start, goal)
            assert abs(result.distance_m - true) < 0.02 * true
            assert result.distance_m > true - RES
            np.testing.assert_allclose(result.path_xy[0], start)
            np.testing.assert_allclose(result.path_xy[-1], goal)
            # Nothing blocks the view, so string pulling leaves the straight segment.
            assert len(result.path_xy) == 2


def test_path_around_wall_is_clear_and_tight() -> None:
    grid = make_grid(walls=((1.0, 2.9, 5.0, 3.1),))
    start, goal = (3.0, 1.5), (3.2, 4.5)
    result = plan(grid, start, [goal])
    straight = math.dist(start, goal)
    # Around the wall's nearer end (x = 1 or 5, plus the inflation): well over the 3 m direct.
    assert result.distance_m > straight + 0.5
    np.testing.assert_allclose(result.path_xy[0], start)
    assert math.dist(result.path_xy[-1], goal) <= 0.25
    assert_path_clear(grid, result.path_xy)
    length = path_length(result.path_xy)
    assert length >= result.distance_m - RES
    assert length <= 1.1 * result.distance_m + 2 * RES
    # The path bends round the wall's end, so it has at least one corner.
    assert len(result.path_xy) >= 3


def test_path_through_rooms_is_clear() -> None:
    # Two walls with door gaps at opposite ends: an S-shaped path.
    walls = ((0.0, 1.9, 4.5, 2.1), (1.5, 3.9, 6.0, 4.1))
    grid = make_grid(walls=walls)
    result = plan(grid, (0.5, 0.5), [(5.5, 5.5)], agent_radius_m=0.15)
    assert_path_clear(grid, result.path_xy, agent_radius_m=0.15)
    length = path_length(result.path_xy)
    assert result.distance_m - RES <= length <= 1.1 * result.distance_m + 2 * RES
    assert result.distance_m > math.dist((0.5, 0.5), (5.5, 5.5)) + 1.0


def test_enclosed_goal_has_no_valid_path() -> None:
    box = ((3.0, 3.0, 4.0, 3.1), (3.0, 3.9, 4.0, 4.0), (3.0, 3.0, 3.1, 4.0), (3.9, 3.0, 4.0, 4.0))
    grid = make_grid(walls=box)
    with pytest.raises(PlanningError) as err:
        plan(grid, (1.0, 1.0), [(3.5, 3.5)])
    assert err.value.code == "NO_VALID_PATH"
    assert "1.000" in err.value.message


@pytest.mark.parametrize("max_distance_m", [None, 2.0])
def test_a_source_in_a_one_cell_pocket_reaches_nothing_else(max_distance_m: float | None) -> None:
    # skfmm finds no zero contour here (no free cell borders the source's): this once escaped
    # /v1/plan as an unhandled ValueError (seen in a 1075-episode run).
    free = np.zeros((20, 20), bool)
    free[5, 5] = True
    free[10:15, 10:15] = True
    field = distance_field(free, np.array([[5.5, 5.5]]), RES, max_distance_m)
    assert np.isfinite(field[5, 5]) and field[5, 5] == pytest.approx(0.0, abs=RES)
    assert np.isinf(np.delete(field.ravel(), 5 * 20 + 5)).all()


@pytest.mark.parametrize("start", [(-0.1, 1.0), (1.0, 6.0), (float("nan"), 1.0), (math.inf, 1.0)])
def test_start_outside_map(start: tuple[float, float]) -> None:
    with pytest.raises(PlanningError) as err:
        plan(make_grid(), start, [(3.0, 3.0)])
    assert err.value.code == "START_OUTSIDE_MAP"
    assert err.value.details is not None and err.value.details["shape"] == [120, 120]


def test_goal_outside_map() -> None:
    grid = make_grid()
    with pytest.raises(PlanningError) as err:
        plan(grid, (1.0, 1.0), [(7.0, 3.0), (3.0, float("nan"))])
    assert err.value.code == "GOAL_OUTSIDE_MAP"
    with pytest.raises(PlanningError) as err:
        plan(grid, (1.0, 1.0), [])
    assert err.value.code == "GOAL_OUTSIDE_MAP"
    # A goal off the map is dropped when another one is on it; goal_index keeps the input order.
    result = plan(grid, (1.0, 1.0), [(7.0, 3.0), (3.0, 1.0)])
    assert result.goal_index == 1
    assert result.distance_m == pytest.approx(2.0, rel=0.02)


def test_start_occupied() -> None:
    grid = make_grid(walls=((2.0, 2.0, 2.5, 2.5),))
    for start in ((2.2, 2.2), (2.56, 2.2)):  # on the box, then within the 0.1 m inflation
        with pytest.raises(PlanningError) as err:
            plan(grid, start, [(5.0, 5.0)])
        assert err.value.code == "START_OCCUPIED"
        assert err.value.details is not None and "cell" in err.value.details
    plan(grid, (2.7, 2.2), [(5.0, 5.0)])  # just clear of the inflation


def test_goal_occupied_beyond_and_within_tolerance() -> None:
    grid = make_grid(walls=((2.0, 2.0, 3.0, 3.0),))
    with pytest.raises(PlanningError) as err:
        plan(grid, (0.5, 0.5), [(2.5, 2.5)])  # box centre: 0.6 m from free space
    assert err.value.code == "GOAL_OCCUPIED"
    assert "2.500" in err.value.message
    # 0.05 m inside the box's edge: the inflated band ends 0.15 m out, within the 0.25 m tolerance.
    goal = (2.5, 2.95)
    result = plan(grid, (2.5, 5.0), [goal])
    assert math.dist(result.path_xy[-1], goal) <= 0.25
    assert_path_clear(grid, result.path_xy)
    assert result.distance_m == pytest.approx(5.0 - 3.15 - 0.025, abs=0.05)
    # The occupied goal is dropped in favour of a free one.
    result = plan(grid, (0.5, 0.5), [(2.5, 2.5), (0.5, 5.0)])
    assert result.goal_index == 1


def test_multiple_goals_pick_the_geodesically_nearest() -> None:
    # Goal 0 is nearer in a straight line but behind a wall; goal 1 is in the open.
    grid = make_grid(walls=((0.0, 2.9, 5.0, 3.1),))
    start = (1.0, 2.0)
    goals = [(1.0, 4.0), (4.0, 1.0)]
    result = plan(grid, start, goals)
    assert result.goal_index == 1
    assert result.distance_m == pytest.approx(math.dist(start, goals[1]), rel=0.02)
    assert math.dist(result.path_xy[-1], goals[1]) <= 0.25
    # Without the wall goal 0 wins.
    result = plan(make_grid(), start, goals)
    assert result.goal_index == 0


def test_path_does_not_drift_to_a_farther_goal() -> None:
    # Goal 1 is nearer (2.90 m at 13 degrees) than goal 0 (3.07 m at 41 degrees). A descent to
    # the plain lowest neighbour favours long diagonal steps, drifts across the boundary
    # between the two basins and ends at goal 0; steepest descent stays with goal 1.
    grid = make_grid((8.0, 8.0))
    goals = [(3.315, 3.012), (3.826, 1.652)]
    result = plan(grid, (1.0, 1.0), goals)
    assert result.goal_index == 1
    assert result.distance_m == pytest.approx(2.90, abs=0.02)
    np.testing.assert_allclose(result.path_xy, [(1.0, 1.0), goals[1]])


def test_unknown_corridor_counts_as_asked() -> None:
    # Two halves split by a wall whose only opening is unknown space.
    grid = make_grid(
        walls=((0.0, 2.9, 2.5, 3.1), (3.5, 2.9, 6.0, 3.1)), unknown=((2.5, 2.9, 3.5, 3.1),)
    )
    start, goal = (1.0, 1.0), (1.0, 5.0)
    result = plan(grid, start, [goal], unknown="free")
    assert result.distance_m < 6.0
    with pytest.raises(PlanningError) as err:
        plan(grid, start, [goal], unknown="occupied")
    assert err.value.code == "NO_VALID_PATH"
    assert "occupied" in err.value.message


def test_inflation_blocks_gaps_narrower_than_the_agent() -> None:
    # Wall across the map with one gap; radius 0.1 m, so the agent is 0.2 m wide.
    def through_gap(gap_m: float) -> bool:
        grid = make_grid(walls=((0.0, 2.9, 3.0, 3.1), (3.0 + gap_m, 2.9, 6.0, 3.1)))
        try:
            plan(grid, (3.0, 1.0), [(3.0, 5.0)], agent_radius_m=0.1)
        except PlanningError as err:
            assert err.code == "NO_VALID_PATH"
            return False
        return True

    assert not through_gap(0.15)
    assert not through_gap(0.20)  # exactly the diameter: no room to spare
    assert through_gap(0.25)
    assert through_gap(0.5)
    # With a smaller agent the 0.15 m gap passes.
    grid = make_grid(walls=((0.0, 2.9, 3.0, 3.1), (3.15, 2.9, 6.0, 3.1)))
    result = plan(grid, (3.0, 1.0), [(3.0, 5.0)], agent_radius_m=0.05)
    assert_path_clear(grid, result.path_xy, agent_radius_m=0.05)


def test_traversible_mask_inflates_by_the_radius() -> None:
    data = np.zeros((21, 21), dtype=np.int8)
    data[10, 10] = 100
    grid = OccupancyGrid(data, RES)
    blocked = ~traversible_mask(grid, agent_radius_m=0.1)
    # Blocked iff the agent's disk at the cell centre overlaps the occupied square.
    assert blocked[10, 8] and blocked[10, 12] and blocked[8, 9] and not blocked[10, 7]
    assert not blocked[8, 8]  # the corner square is 0.106 m away
    assert blocked.sum() == 21
    assert traversible_mask(grid, agent_radius_m=0.0).sum() == 21 * 21 - 1
    data[0, 0] = -1
    grid = OccupancyGrid(data, RES)
    assert traversible_mask(grid, unknown="free")[0, 0]
    assert not traversible_mask(grid, unknown="occupied")[2, 0]
    with pytest.raises(ValueError, match="unknown must be 'free' or 'occupied', got 'maybe'"):
        traversible_mask(grid, unknown="maybe")  # type: ignore[arg-type]


def test_segment_check_rejects_corner_cuts() -> None:
    traversible = np.ones((4, 4), dtype=bool)
    traversible[1, 2] = traversible[2, 1] = False
    # Through the corner point shared by the two blocked cells.
    assert not segment_is_traversible(traversible, (1.5, 1.5), (2.5, 2.5))
    assert not segment_is_traversible(traversible, (0.5, 0.5), (3.5, 3.5))
    assert segment_is_traversible(traversible, (0.5, 0.5), (0.5, 3.5))
    assert not segment_is_traversible(traversible, (0.5, 0.5), (0.5, 4.5))  # leaves the grid
    assert segment_is_traversible(traversible, (0.0, 0.0), (0.0, 0.9))  # along the outer edge


def test_goal_on_the_map_edge_and_in_the_start_cell() -> None:
    grid = make_grid()
    result = plan(grid, (0.5, 0.5), [(0.0, 0.0)], agent_radius_m=0.0, goal_tolerance_m=0.0)
    np.testing.assert_allclose(result.path_xy[-1], (0.0, 0.0))
    assert result.distance_m == pytest.approx(math.sqrt(0.5), rel=0.03)
    result = plan(grid, (3.01, 3.01), [(3.02, 3.03)], goal_tolerance_m=0.0, heading_rad=0.0)
    np.testing.assert_allclose(result.path_xy, [(3.01, 3.01), (3.02, 3.03)])
    assert result.distance_m < RES


def test_descent_never_cuts_a_corner() -> None:
    inf = math.inf
    # The only lower cell is diagonal, between two blocked cells: no legal step.
    assert descend(np.array([[2.0, inf], [inf, 0.0]]), (0, 0)) == [(0, 0)]
    # With one side open the walk goes round the corner instead.
    assert descend(np.array([[2.0, 1.8], [inf, 0.0]]), (0, 0)) == [(0, 0), (0, 1), (1, 1)]
    # Steepest per unit length: an orthogonal drop of 1.0 beats a diagonal drop of 1.3.
    field = np.array([[5.0, 5.0, 5.0], [5.0, 3.0, 2.0], [5.0, 5.0, 1.7]])
    assert descend(field, (1, 1))[1] == (1, 2)


@pytest.mark.parametrize(
    ("heading_deg", "expected"),
    [(90.0, "move_forward"), (0.0, "turn_left"), (180.0, "turn_right"), (-90.0, "turn_left")],
)
def test_next_action_turns_toward_the_goal(heading_deg: float, expected: str) -> None:
    # Goal straight up (+y) from the start; heading is CCW from +x.
    grid = make_grid()
    result = plan(grid, (3.0, 1.0), [(3.0, 5.0)], heading_rad=math.radians(heading_deg))
    assert result.next_action == expected
    assert result.next_action in ACTIONS


def test_next_action_stop_and_none() -> None:
    grid = make_grid()
    result = plan(grid, (3.0, 3.0), [(3.1, 3.1)], heading_rad=0.0)
    assert result.reached and result.next_action == "stop"
    result = plan(grid, (3.0, 3.0), [(3.1, 3.1)])
    assert result.reached and result.next_action == "stop"
    result = plan(grid, (1.0, 1.0), [(3.0, 3.0)])
    assert not result.reached and result.next_action is None


def test_next_action_turns_away_from_a_wall_it_faces() -> None:
    # Facing a wall 0.2 m ahead with the goal beyond it: every forward move is blocked or worse,
    # so the agent turns toward the way round (the wall's right end, to its right).
    grid = make_grid(walls=((0.0, 2.9, 4.0, 3.1),))
    result = plan(grid, (3.5, 2.6), [(3.5, 4.0)], heading_rad=math.radians(90.0))
    assert result.next_action == "turn_right"


def test_distance_field_band() -> None:
    grid = make_grid(walls=((1.0, 2.9, 5.0, 3.1),))
    traversible = traversible_mask(grid)
    source = np.array([[20.3, 60.7]])
    full = distance_field(traversible, source, RES)
    band = distance_field(traversible, source, RES, max_distance_m=1.5)
    assert np.isinf(band[full > 1.5]).all()
    inside = full <= 1.45
    assert inside.sum() > 1000
    np.testing.assert_allclose(band[inside], full[inside], atol=1e-9)
    assert np.isinf(full[~traversible]).all()
    assert np.isfinite(full[traversible]).all()  # one connected room


def test_repeated_plans_are_identical() -> None:
    grid = make_grid(walls=((1.0, 2.9, 5.0, 3.1),))
    first = plan(grid, (3.0, 1.5), [(3.2, 4.5)], heading_rad=0.3)
    for _ in range(3):
        again = plan(grid, (3.0, 1.5), [(3.2, 4.5)], heading_rad=0.3)
        assert again.distance_m == first.distance_m
        assert again.next_action == first.next_action
        np.testing.assert_array_equal(again.path_xy, first.path_xy)


def test_empty_map_is_invalid() -> None:
    grid = OccupancyGrid(np.zeros((0, 5), dtype=np.int8), RES)
    with pytest.raises(PlanningError) as err:
        plan(grid, (0.0, 0.0), [(0.1, 0.1)])
    assert err.value.code == "INVALID_MAP"


def test_next_action_on_a_given_field() -> None:
    # A bowl around the start: every move goes uphill, so the agent turns toward the hint.
    traversible = np.ones((40, 40), dtype=bool)
    rows, cols = np.mgrid[0:40, 0:40] + 0.5
    start = (20.3, 20.6)
    field = np.hypot(rows - start[0], cols - start[1]) + 1.0
    left = next_action(field, traversible, start, 0.0, 5.0, toward_rc=(30.0, 21.0))
    right = next_action(field, traversible, start, 0.0, 5.0, toward_rc=(10.0, 21.0))
    assert (left, right) == ("turn_left", "turn_right")
    assert next_action(field, traversible, start, 0.0, 5.0, stop_distance_m=1.5) == "stop"
    # A slope falling toward +col: facing it moves forward; facing away turns (ties go left).
    slope = 100.0 - cols
    assert next_action(slope, traversible, start, 0.0, 5.0) == "move_forward"
    assert next_action(slope, traversible, start, math.pi, 5.0) == "turn_left"
    # A wall one cell ahead blocks the forward move; the best valid move starts with a turn.
    traversible[:, 22:24] = False
    assert next_action(slope, traversible, start, 0.0, 5.0) in ("turn_left", "turn_right")


def test_distance_field_edge_cases() -> None:
    traversible = np.ones((30, 30), dtype=bool)
    traversible[10, 10] = False
    assert np.isinf(distance_field(traversible, np.empty((0, 2)), RES)).all()
    # Sources off the grid or on a blocked cell are ignored.
    assert np.isinf(distance_field(traversible, np.array([[10.5, 10.5], [-1.0, 3.0]]), RES)).all()
    # A map small enough to lie inside the source disk: straight-line distances.
    tiny = np.ones((2, 2), dtype=bool)
    field = distance_field(tiny, np.array([[0.5, 0.5]]), RES)
    np.testing.assert_allclose(field, RES * np.array([[0.0, 1.0], [1.0, math.sqrt(2.0)]]))
    # Several sources: the field is the distance to the nearest one.
    field = distance_field(traversible, np.array([[5.5, 5.5], [25.5, 25.5]]), RES)
    assert sample_field(field, (5.5, 8.5)) == pytest.approx(3 * RES, abs=0.3 * RES)
    assert sample_field(field, (25.5, 20.5)) == pytest.approx(5 * RES, abs=0.3 * RES)


def test_many_goals_and_bad_options() -> None:
    grid = make_grid(walls=((1.0, 2.9, 5.0, 3.1),))
    rng = np.random.default_rng(3)
    goals = rng.uniform(0.3, 5.7, size=(100, 2))
    goals = goals[
        traversible_mask(grid)[(goals[:, 1] / RES).astype(int), (goals[:, 0] / RES).astype(int)]
    ]
    start = (3.0, 1.5)
    result = plan(grid, start, goals)
    # The descent ends at the goal whose basin holds the start: no goal is much nearer.
    traversible = traversible_mask(grid)
    field = distance_field(traversible, np.array([[start[1] / RES, start[0] / RES]]), RES)
    to_goals = [sample_field(field, (y / RES, x / RES)) for x, y in goals]
    assert result.distance_m <= min(to_goals) + 2 * RES
    np.testing.assert_allclose(result.path_xy[-1], goals[result.goal_index])
    with pytest.raises(ValueError, match="goal_tolerance_m must be finite and >= 0, got nan"):
        plan(grid, start, goals, goal_tolerance_m=float("nan"))
    with pytest.raises(ValueError, match=r"heading_rad must be finite, got .*, inf"):
        plan(grid, start, goals, heading_rad=float("inf"))


def _outcome(grid: OccupancyGrid, start, goals, heading: float, unknown: str):
    try:
        p = plan(grid, start, goals, heading_rad=heading, agent_radius_m=0.18, unknown=unknown)
    except PlanningError as exc:
        return ("error", exc.code)
    return (p.distance_m, p.path_xy.tolist(), p.next_action, p.goal_index, p.reached)


def test_the_banded_first_march_plans_exactly_as_the_whole_grid(monkeypatch):
    """Real house maps (the embedded simulator's), part of them unknown as a robot's map is,
    random starts and goals near and far: the plan with the band is the whole grid's plan."""
    from service.planning import fmm_planner
    from sim_runner.embedded import EmbeddedEnv

    env = EmbeddedEnv()
    rng = np.random.default_rng(0)
    compared = banded_kept = 0
    for scene in env.scenes("val")[:3]:
        env.load(scene)
        house = env.top_down_map()
        for trial in range(12):
            data = house.data.copy()
            if trial % 2:  # a robot's partial map: a random half-plane unknown
                rows = np.arange(data.shape[0])[:, None]
                cols = np.arange(data.shape[1])[None, :]
                a = rng.uniform(0, 2 * math.pi)
                cut = rng.uniform(0.3, 0.7) * (data.shape[0] * abs(math.sin(a)) + data.shape[1])
                data[(rows * math.sin(a) + cols * math.cos(a)) > cut] = -1
            grid = OccupancyGrid(data, house.resolution_m, house.origin_xy)
            start = env.sample_navigable(rng)
            goals = [env.sample_navigable(rng) for _ in range(int(rng.integers(1, 4)))]
            if trial % 3 == 0:  # a goal a step or two away
                goals = [(start[0] + rng.uniform(-0.6, 0.6), start[1] + rng.uniform(-0.6, 0.6))]
            heading = float(rng.uniform(-math.pi, math.pi))
            unknown = "free" if trial % 4 < 2 else "occupied"
            banded = _outcome(grid, start, goals, heading, unknown)
            monkeypatch.setattr(fmm_planner, "FIRST_BAND", None)
            whole = _outcome(grid, start, goals, heading, unknown)
            monkeypatch.setattr(fmm_planner, "FIRST_BAND", (1.5, 1.0))
            assert banded == whole, (scene, trial)
            compared += 1
            straight = min(math.dist(start, g) for g in goals)
            banded_kept += whole[0] != "error" and whole[0] + 0.4 <= 1.5 * straight + 1.0
    assert compared == 36
    assert banded_kept >= 10  # the band was used, not only the fallback


@pytest.mark.parametrize("row", [0.0, 0.5, 0.999])
def test_a_source_whose_disk_the_grid_cuts_gets_straight_line_distances(row: float) -> None:
    """A one-row map of 2 m cells: the source's disk (2 cells) runs past the grid's edge, so
    its rim is on one side only. Inside it the field is the straight line (it was 0 beside
    the source, and a plan 3.1 m long said 'reached'); beyond it the march goes on."""
    traversible = np.ones((1, 4), bool)
    source = np.array([[row, 1.5625]])
    centres = np.hypot(0.5 - row, np.arange(4) + 0.5 - 1.5625) * 2.0
    for band in (None, 5.6875):
        field = distance_field(traversible, source, 2.0, max_distance_m=band)
        np.testing.assert_allclose(field[0, :3], centres[:3], atol=1e-9)
        assert abs(field[0, 3] - centres[3]) < 0.1 * 2.0
    grid = OccupancyGrid(np.zeros((1, 4), np.int8), 2.0, (0.0, 0.0))
    result = plan(grid, (0.0, 0.0, 0.0), [(3.125, 2.0 * row)], agent_radius_m=0.0,
                  goal_tolerance_m=0.0)  # fmt: skip
    assert not result.reached and result.next_action is None
    assert result.distance_m >= math.hypot(3.125, 2.0 * row) - 1.5 * 2.0


def test_a_start_on_a_goal_far_from_its_cell_centre_stops_there() -> None:
    """2 m cells: the start lies on goal 0 at its cell's corner, 1.41 m from the centre the
    field is read at; goal 1 lies 0.25 m from its own cell's centre, 3 m away. The plan is
    goal 0, 0 m, reached (the descent from the start's cell went to goal 1)."""
    grid = OccupancyGrid(np.zeros((3, 6), np.int8), 2.0, (0.0, 0.0))
    goals = [(0.0, 0.0), (3.25, 3.0)]
    result = plan(grid, (0.0, 0.0), goals, heading_rad=0.0, agent_radius_m=0.0,
                  goal_tolerance_m=0.0)  # fmt: skip
    assert result.goal_index == 0 and result.reached and result.next_action == "stop"
    assert result.distance_m == 0.0
