"""Property tests over the whole input space the API accepts: the planner and the session
policy raise only their documented errors, and the planner's plans are sound.

The bounds are the schemas' (service.api.schemas): coordinates within MAX_COORD_M, map cells
of MIN_RESOLUTION_M to MAX_RESOLUTION_M, inflation within MAX_INFLATION_CELLS cells, goal
tolerance within MAX_TOLERANCE_CELLS cells, headings within MAX_HEADING_RAD, values and lambdas
within MAX_VALUE. Grids here are small (the cell budget is the server's setting). How long a
call takes is measured in benchmarks/bench_plan.py, not bounded here (a wall-clock bound inside
a property races the machine's load).
"""

from __future__ import annotations

import itertools
from collections import Counter

import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from client.grid import OccupancyGrid
from service.api.schemas import (
    MAX_COORD_M,
    MAX_HEADING_RAD,
    MAX_INFLATION_CELLS,
    MAX_RESOLUTION_M,
    MAX_TOLERANCE_CELLS,
    MAX_VALUE,
    MIN_RESOLUTION_M,
)
from service.planning import PlanningError, plan
from service.planning.errors import ERROR_CODES
from service.policy import PolicyInputError, SessionConfig, SessionState

coord = st.floats(-MAX_COORD_M, MAX_COORD_M, allow_nan=False)
heading = st.floats(-MAX_HEADING_RAD, MAX_HEADING_RAD, allow_nan=False)
resolution = st.floats(MIN_RESOLUTION_M, MAX_RESOLUTION_M, allow_nan=False)


@st.composite
def grids(draw: st.DrawFn) -> OccupancyGrid:
    h, w = draw(st.integers(1, 48)), draw(st.integers(1, 48))
    seed = draw(st.integers(0, 2**32 - 1))
    # Each cell unknown, free, half-known or occupied, the share of obstacles drawn per grid.
    blocked = draw(st.sampled_from([0.0, 0.05, 0.15, 1 / 3]))
    shares = np.array([1.0, 6.0, 1.0, 0.0]) * (1 - blocked) / 8 + np.array([0, 0, 0, blocked])
    values = np.random.default_rng(seed).choice(
        np.array([-1, 0, 50, 100], np.int8), (h, w), p=shares
    )
    near = st.floats(-2 * w * MAX_RESOLUTION_M, 2 * w * MAX_RESOLUTION_M, allow_nan=False)
    origin = draw(st.one_of(st.tuples(coord, coord), st.tuples(near, near)))
    return OccupancyGrid(values, draw(resolution), origin)


def point_near(grid: OccupancyGrid) -> st.SearchStrategy:
    (h, w), res, (ox, oy) = grid.shape, grid.resolution_m, grid.origin_xy
    inside = st.tuples(
        st.floats(ox - res, ox + (w + 1) * res, allow_nan=False),
        st.floats(oy - res, oy + (h + 1) * res, allow_nan=False),
    )
    return st.one_of(inside, st.tuples(coord, coord))


def inside(grid: OccupancyGrid) -> st.SearchStrategy:
    """Points on the grid (most examples plan from and to such points)."""
    (h, w), res, (ox, oy) = grid.shape, grid.resolution_m, grid.origin_xy
    fraction = st.floats(0.0, 1.0, exclude_max=True)
    return st.tuples(fraction, fraction).map(lambda f: (ox + f[0] * w * res, oy + f[1] * h * res))


def blocked_cells(grid: OccupancyGrid, unknown: str) -> np.ndarray:
    """(H, W) bool: cells no path may enter (occupied, and unknown when unknown='occupied')."""
    return grid.occupied() if unknown == "free" else ~grid.free()


def path_enters(grid: OccupancyGrid, blocked: np.ndarray, path_xy: np.ndarray) -> list:
    """Cells of ``blocked`` that the polyline passes through, sampled every 1/20 of a cell."""
    res, (ox, oy) = grid.resolution_m, grid.origin_xy
    hits = set()
    for a, b in itertools.pairwise(path_xy):
        n = max(2, int(np.ceil(20 * np.hypot(*(b - a)) / res)) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        pts = a + t * (b - a)
        rows = np.floor((pts[:, 1] - oy) / res).astype(int)
        cols = np.floor((pts[:, 0] - ox) / res).astype(int)
        ok = (rows >= 0) & (rows < grid.shape[0]) & (cols >= 0) & (cols < grid.shape[1])
        hits |= {(r, c) for r, c in zip(rows[ok], cols[ok], strict=True) if blocked[r, c]}
    return sorted(hits)


def test_the_planner_raises_only_planning_errors_and_its_plans_are_sound() -> None:
    """Over grids, starts, goals and options the API accepts: each call plans or raises a
    PlanningError; a plan starts at the start, ends within the tolerance of the goal it names,
    never enters a blocked cell, and is no shorter than the straight line. Most starts and
    goals are drawn on the grid so that most examples reach a plan; the share is checked."""
    outcomes: Counter[str] = Counter()

    @settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(data=st.data(), grid=grids())
    def plans(data: st.DataObject, grid: OccupancyGrid) -> None:
        res = grid.resolution_m
        # Mostly radii of up to a cell (larger ones block most cells of these small grids).
        small = st.floats(0.0, min(2.0, MAX_INFLATION_CELLS * res, res))
        radius = data.draw(
            st.one_of(small, small, st.floats(0.0, min(2.0, MAX_INFLATION_CELLS * res)))
        )
        tolerance = data.draw(st.floats(0.0, min(10.0, MAX_TOLERANCE_CELLS * res)))
        anywhere = point_near(grid)
        start = data.draw(st.one_of(inside(grid), inside(grid), inside(grid), anywhere))
        goals = data.draw(
            st.lists(st.one_of(inside(grid), inside(grid), anywhere), min_size=1, max_size=4)
        )
        head = data.draw(st.one_of(st.none(), heading))
        unknown = data.draw(st.sampled_from(["free", "occupied"]))
        try:
            result = plan(
                grid,
                start,
                goals,
                heading_rad=head,
                agent_radius_m=radius,
                goal_tolerance_m=tolerance,
                unknown=unknown,
            )
        except PlanningError as e:
            assert e.code in ERROR_CODES
            outcomes[e.code] += 1
            event(e.code)
            return
        outcomes["plan"] += 1
        event("plan")
        path = result.path_xy
        assert np.isfinite(result.distance_m) and np.isfinite(path).all()
        assert 0 <= result.goal_index < len(goals)
        np.testing.assert_allclose(path[0], start, atol=1e-9)
        goal = np.asarray(goals[result.goal_index], dtype=np.float64)
        assert np.hypot(*(path[-1] - goal)) <= tolerance + 1e-6 * max(1.0, res)
        assert path_enters(grid, blocked_cells(grid, unknown), path) == []
        straight = float(np.hypot(*(path[-1] - path[0])))
        assert result.distance_m >= straight - 1.5 * res

    plans()
    total = sum(outcomes.values())
    print(f"planner property: {dict(outcomes)} over {total} examples")
    assert outcomes["plan"] >= 0.25 * total, dict(outcomes)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), grid=grids())
def test_the_session_policy_raises_only_input_errors(
    data: st.DataObject, grid: OccupancyGrid
) -> None:
    lambdas = data.draw(st.lists(st.floats(-MAX_VALUE, MAX_VALUE), min_size=3, max_size=3))
    res = grid.resolution_m
    radius = data.draw(st.floats(0.0, min(2.0, MAX_INFLATION_CELLS * res)))
    config = SessionConfig.create(
        "toilet", None, lambdas, map_resolution_m=res, agent_radius_m=radius
    )
    state = SessionState(config)
    for _ in range(data.draw(st.integers(1, 4))):
        x, y = data.draw(point_near(grid))
        values = data.draw(
            st.one_of(
                st.none(), st.lists(st.floats(-MAX_VALUE, MAX_VALUE), min_size=12, max_size=12)
            )
        )
        feedback = data.draw(st.sampled_from([None, "reached", "infeasible", "timeout"]))
        try:
            decision = state.step(
                (x, y, data.draw(heading)),
                panorama_values=None if values is None else np.asarray(values),
                grid=data.draw(st.sampled_from([grid, None])),
                feedback=feedback,
            )
        except PolicyInputError:
            continue
        assert np.isfinite(decision.score)
        assert np.isfinite(decision.goals_xy).all()
        state = SessionState.from_bytes(state.to_bytes())  # and it still serialises
