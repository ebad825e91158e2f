"""Property tests over the whole input space the API accepts: the planner and the session
policy raise only their documented errors, and each call stays within a time bound.

The bounds are the schemas' (service.api.schemas): coordinates within MAX_COORD_M, map cells
of MIN_RESOLUTION_M to MAX_RESOLUTION_M, inflation within MAX_INFLATION_CELLS cells, goal
tolerance within MAX_TOLERANCE_CELLS cells, headings within MAX_HEADING_RAD, values and lambdas
within MAX_VALUE. Grids here are small (the cell budget is the server's setting).
"""

from __future__ import annotations

import time

import numpy as np
from hypothesis import HealthCheck, given, settings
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
from service.policy import PolicyInputError, SessionConfig, SessionState

CALL_BUDGET_S = 2.0
coord = st.floats(-MAX_COORD_M, MAX_COORD_M, allow_nan=False)
heading = st.floats(-MAX_HEADING_RAD, MAX_HEADING_RAD, allow_nan=False)
resolution = st.floats(MIN_RESOLUTION_M, MAX_RESOLUTION_M, allow_nan=False)


@st.composite
def grids(draw: st.DrawFn) -> OccupancyGrid:
    h, w = draw(st.integers(1, 48)), draw(st.integers(1, 48))
    seed = draw(st.integers(0, 2**32 - 1))
    values = np.random.default_rng(seed).choice(np.array([-1, 0, 0, 0, 50, 100], np.int8), (h, w))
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


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), grid=grids())
def test_the_planner_raises_only_planning_errors(data: st.DataObject, grid: OccupancyGrid) -> None:
    res = grid.resolution_m
    radius = data.draw(st.floats(0.0, min(2.0, MAX_INFLATION_CELLS * res)))
    tolerance = data.draw(st.floats(0.0, min(10.0, MAX_TOLERANCE_CELLS * res)))
    start = data.draw(point_near(grid))
    goals = data.draw(st.lists(point_near(grid), min_size=1, max_size=4))
    head = data.draw(st.one_of(st.none(), heading))
    unknown = data.draw(st.sampled_from(["free", "occupied"]))
    t0 = time.perf_counter()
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
    except PlanningError:
        pass
    else:
        assert np.isfinite(result.distance_m) and np.isfinite(result.path_xy).all()
        assert 0 <= result.goal_index < len(goals)
    assert time.perf_counter() - t0 < CALL_BUDGET_S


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
        t0 = time.perf_counter()
        try:
            decision = state.step(
                (x, y, data.draw(heading)),
                panorama_values=None if values is None else np.asarray(values),
                grid=data.draw(st.sampled_from([grid, None])),
                feedback=feedback,
            )
        except PolicyInputError:
            continue
        finally:
            assert time.perf_counter() - t0 < CALL_BUDGET_S
        assert np.isfinite(decision.score)
        assert np.isfinite(decision.goals_xy).all()
        state = SessionState.from_bytes(state.to_bytes())  # and it still serialises
