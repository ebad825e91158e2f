"""SessionState.step: nodes, pops, feasibility on the map, Policy Stop, serialisation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from client.grid import OccupancyGrid
from client.vocabulary import DIRECTIONS
from service.planning import traversible_mask
from service.policy.high_level import PolicyInputError, SessionConfig, SessionState
from service.policy.stopping import Detection

RES = 0.05


def room_map() -> OccupancyGrid:
    """10 x 10 m, origin (-5, -5): outer walls, a wall at x = 1 from y = -5 to 2 (gap above)."""
    data = np.zeros((200, 200), np.int8)
    data[:3, :] = data[-3:, :] = data[:, :3] = data[:, -3:] = 100
    data[:140, 119:122] = 100  # x in [0.95, 1.1), y < 2
    return OccupancyGrid(data, RES, (-5.0, -5.0))


def values(best: int | None = None, seed: int = 0) -> np.ndarray:
    v = np.random.default_rng(seed).uniform(0.0, 0.3, DIRECTIONS)
    if best is not None:
        v[best] = 0.9
    return v


def no_detections() -> list[list[Detection]]:
    return [[] for _ in range(DIRECTIONS)]


def test_goals_follow_the_best_direction_and_avoid_obstacles() -> None:
    grid = room_map()
    s = SessionState(SessionConfig.create("toilet"))
    d = s.step((0.0, 0.0, 0.0), panorama_values=values(best=0), grid=grid)
    # Direction 0 faces +x, where the wall at x = 1 cuts the 1-2 m wedge: goals in the
    # (inflated) wall are dropped; those beyond it are reachable round its end and stay.
    assert d.action == "goal" and (d.node, d.direction) == (0, 0)
    assert len(d.goals_xy) > 0
    trav = traversible_mask(grid, 0.1)
    for x, y in d.goals_xy:
        r, c = grid.world_to_cell(x, y)
        assert trav[r, c]
        assert 1.0 <= math.hypot(x, y) <= 2.0
        assert abs(math.atan2(y, x)) <= math.radians(7) + 1e-9
    assert len(d.goals_xy) < 100  # the ones in the wall were dropped
    assert s.graph.heap_size == 11


def test_unreachable_goals_are_dropped() -> None:
    data = np.zeros((100, 100), np.int8)
    data[:, 60:63] = 100  # a full wall: the east side is unreachable
    grid = OccupancyGrid(data, RES, (0.0, 0.0))
    s = SessionState(SessionConfig.create("bed"))
    v = values(best=0)  # best direction faces east, across the wall
    d = s.step((2.5, 2.5, 0.0), panorama_values=v, grid=grid)
    # Direction 0 (east) has goals beyond the wall only: all unreachable, so it was skipped.
    assert d.action == "goal" and d.direction != 0
    assert not s.graph.open[0, 0]


def test_topological_exploration_prefers_the_nearer_direction_after_moving() -> None:
    s = SessionState(SessionConfig.create("chair", method="topological_exploration"))
    s.step((0.0, 0.0, 0.0), panorama_values=np.zeros(DIRECTIONS), grid=room_map())
    s2 = SessionState(SessionConfig.create("chair", method="topological_exploration"))
    s2.step((0.0, 0.0, 0.0), panorama_values=np.zeros(DIRECTIONS), grid=room_map())
    # Same graph; report different positions without a panorama: the pops differ.
    a = s.step((-1.5, 0.0, 0.0), feedback="infeasible")
    b = s2.step((0.0, 1.5, 0.0), feedback="infeasible")
    assert a.direction != b.direction
    # The direction towards the agent (6, west, for A; 3, north, for B) or a neighbour of it
    # (goals right beside where the agent stands are rejected as backtracking) ...
    assert abs(a.direction - 6) <= 1 and abs(b.direction - 3) <= 1, (a.direction, b.direction)

    # ... so each run's goals are nearer its own agent than the other run's goals are.
    def mean_distance(goals: np.ndarray, xy: tuple[float, float]) -> float:
        return float(np.hypot(*(goals - np.array(xy)).T).mean())

    assert mean_distance(a.goals_xy, (-1.5, 0.0)) < mean_distance(b.goals_xy, (-1.5, 0.0)) - 1
    assert mean_distance(b.goals_xy, (0.0, 1.5)) < mean_distance(a.goals_xy, (0.0, 1.5)) - 1


def test_backtrack_rejection_drops_goals_near_visited_positions() -> None:
    def run(backtrack: bool):
        s = SessionState(SessionConfig.create("bed", backtrack_rejection=backtrack))
        s.step((1.5, 0.0, 0.0), panorama_values=np.zeros(DIRECTIONS), grid=room_map())
        # Back at the origin, the best direction (0, east) points straight at (1.5, 0), where
        # the agent has been: every goal of its 1-2 m wedge is within 0.9 m of that position.
        return s, s.step((0.0, 0.0, 0.0), panorama_values=values(best=0), feedback="reached")

    on_state, on = run(True)
    _, off = run(False)
    assert (off.node, off.direction) == (1, 0)
    assert (np.linalg.norm(off.goals_xy - [1.5, 0.0], axis=1) < 0.9).any()
    assert (on.node, on.direction) != (1, 0)
    assert not on_state.graph.open[1, 0]  # popped and dropped, not left in the heap
    dist = np.linalg.norm(on.goals_xy[:, None, :] - on_state.visited_xy[None], axis=-1)
    assert (dist >= 0.9).all()


def test_exhausted_when_every_direction_is_popped_and_revived_by_a_panorama() -> None:
    s = SessionState(SessionConfig.create("couch", k=5, backtrack_rejection=False))
    s.step((0.0, 0.0, 0.0), panorama_values=values())
    for _ in range(DIRECTIONS - 1):
        assert s.step((0.0, 0.0, 0.0), feedback="infeasible").action == "goal"
    d = s.step((0.0, 0.0, 0.0), feedback="infeasible")
    assert d.action == "exhausted" and s.status == "exhausted" and s.graph.heap_size == 0
    d = s.step((1.0, 0.0, 0.0), panorama_values=values(), feedback="reached")
    assert d.action == "goal" and s.status == "active" and s.graph.heap_size == 11


def test_policy_stop_fires_only_for_a_close_confident_target() -> None:
    cfg = SessionConfig.create("toilet", stop_distance_m=1.0)
    far = no_detections()
    far[3] = [Detection("toilet", 0.95, 2.5)]
    weak = no_detections()
    weak[3] = [Detection("toilet", 0.7, 0.5)]
    other = no_detections()
    other[3] = [Detection("bed", 0.99, 0.5)]
    near = no_detections()
    near[5] = [Detection("toilet", 0.8, 0.6), Detection("toilet", 0.9, 0.9)]
    for det in (far, weak, other):
        assert (
            SessionState(cfg).step((0, 0, 0), panorama_values=values(), detections=det).action
            == "goal"
        )
    s = SessionState(cfg)
    d = s.step((0, 0, 0), panorama_values=values(), detections=near)
    assert (d.action, d.direction, d.score) == ("stop", 5, 0.9) and s.status == "stopped"
    with pytest.raises(PolicyInputError) as err:
        s.step((0, 0, 0), panorama_values=values())
    assert err.value.code == "SESSION_STOPPED"
    # With Policy Stop off (oracle stopping), the same detections only steer.
    s = SessionState(SessionConfig.create("toilet", stop_distance_m=1.0, policy_stop=False))
    d = s.step((0, 0, 0), panorama_values=values(), detections=near)
    assert d.action == "goal" and d.direction == 5  # 1[D >= 0.5](1 + D) dominates


def test_detection_seeker_ignores_values() -> None:
    s = SessionState(SessionConfig.create("bed", method="detection_seeker"))
    det = no_detections()
    det[8] = [Detection("bed", 0.6)]
    d = s.step((0, 0, 0), panorama_values=values(best=2), detections=det)
    assert d.direction == 8


def test_serialised_state_continues_identically() -> None:
    grid = room_map()
    script = [
        dict(pose=(0.0, 0.0, 0.3), panorama_values=values(seed=1), grid=grid),
        dict(pose=(-0.5, 1.0, 1.0), feedback="infeasible"),
        dict(pose=(-1.0, 1.5, 2.0), panorama_values=values(seed=2), feedback="reached"),
        dict(pose=(-1.2, 2.5, 2.0), feedback="infeasible", grid=grid),
        dict(pose=(-1.4, 2.0, 2.0), panorama_values=values(seed=3), feedback="timeout"),
    ]
    live = SessionState(SessionConfig.create("couch", seed=11))
    stored = SessionState(SessionConfig.create("couch", seed=11)).to_bytes()
    for call in script:
        call = dict(call)
        pose = call.pop("pose")
        a = live.step(pose, **call)
        state = SessionState.from_bytes(stored)
        b = state.step(pose, **call)
        stored = state.to_bytes()
        assert (a.action, a.node, a.direction) == (b.action, b.node, b.direction)
        np.testing.assert_array_equal(a.goals_xy, b.goals_xy)
    restored = SessionState.from_bytes(stored)
    np.testing.assert_array_equal(restored.graph.open, live.graph.open)
    np.testing.assert_array_equal(restored.grid.data, grid.data)
    assert restored.last.node == live.last.node and restored.pops == live.pops


def test_same_seed_same_goals_other_seed_other_goals() -> None:
    def run(seed: int) -> np.ndarray:
        s = SessionState(SessionConfig.create("bed", seed=seed))
        return s.step((0, 0, 0), panorama_values=values(best=4), grid=room_map()).goals_xy

    np.testing.assert_array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


@pytest.mark.parametrize(
    ("kwargs", "code"),
    [
        (dict(pose=(math.nan, 0.0, 0.0), panorama_values=np.zeros(12)), "INVALID_POSE"),
        (dict(pose=(0.0, 0.0, 0.0), panorama_values=np.zeros(11)), "INVALID_PANORAMA"),
        (dict(pose=(0.0, 0.0, 0.0), panorama_values=np.full(12, np.inf)), "INVALID_PANORAMA"),
        (
            dict(pose=(0.0, 0.0, 0.0), panorama_values=np.zeros(12), detections=[[]] * 11),
            "INVALID_DETECTIONS",
        ),
        (dict(pose=(0.0, 0.0, 0.0), feedback="reached"), "PANORAMA_REQUIRED"),
        (
            dict(
                pose=(0.0, 0.0, 0.0),
                panorama_values=np.zeros(12),
                grid=OccupancyGrid(np.zeros((10, 10), np.int8), 0.1, (-1.0, -1.0)),
            ),
            "MAP_RESOLUTION_MISMATCH",
        ),
        (dict(pose=(9.0, 0.0, 0.0), panorama_values=np.zeros(12)), "POSE_OUTSIDE_MAP"),
    ],
)
def test_rejected_calls_leave_the_state_unchanged(kwargs: dict, code: str) -> None:
    s = SessionState(SessionConfig.create("bed", seed=5))
    s.step((0.0, 0.0, 0.0), panorama_values=values(), grid=room_map())
    before = s.to_bytes()
    kwargs = dict(kwargs)
    pose = kwargs.pop("pose")
    with pytest.raises(PolicyInputError) as err:
        s.step(pose, **kwargs)
    assert err.value.code == code
    assert s.to_bytes() == before


def test_first_call_needs_a_panorama() -> None:
    with pytest.raises(PolicyInputError) as err:
        SessionState(SessionConfig.create("bed")).step((0, 0, 0))
    assert err.value.code == "PANORAMA_REQUIRED"


def test_config_presets_and_validation() -> None:
    assert SessionConfig.create("bed").lambdas == (1.0, 1.0, 1.0)
    assert SessionConfig.create("bed", method="detection_seeker").lambdas == (0.0, 1.0, 1.0)
    c = SessionConfig.create("bed", lambdas=[0.5, 1, 1])
    assert c.method == "custom" and c.lambdas == (0.5, 1.0, 1.0)
    assert SessionConfig.create("toilet").stop_distance_m == 1.2
    with pytest.raises(ValueError, match="unknown category"):
        SessionConfig.create("sofa")
    with pytest.raises(ValueError, match="unknown method"):
        SessionConfig.create("bed", method="random")


def test_an_agent_brushing_a_wall_still_gets_reachable_goals() -> None:
    grid = room_map()
    # 5 cm from the wall at x = 0.95: inside its 0.1 m inflation band.
    s = SessionState(SessionConfig.create("bed", method="topological_exploration"))
    d = s.step((0.9, -2.0, math.pi), panorama_values=np.zeros(DIRECTIONS), grid=grid)
    assert d.action == "goal" and len(d.goals_xy) > 0
    assert (d.goals_xy[:, 0] < 0.95).all()  # west of the wall, on the agent's side
    assert np.isfinite(s.current_scores()).sum() == 11
