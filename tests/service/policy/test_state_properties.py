"""SessionState through bytes, over many call sequences: a state stored after any call and
loaded again is the same state (byte for byte) and continues exactly as the live one."""

from __future__ import annotations

from collections import Counter

import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from client.detections import Detection
from client.grid import OccupancyGrid
from client.vocabulary import CATEGORIES, DIRECTIONS
from service.policy.high_level import PolicyInputError, SessionConfig, SessionState

RES = 0.05  # the sessions' map resolution
unit = st.floats(0.0, 1.0, allow_nan=False)
poses = st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0), st.floats(-3.1, 3.1))


def room() -> OccupancyGrid:
    """6 x 6 m around the origin, walls round it and a block in one corner."""
    data = np.zeros((120, 120), np.int8)
    data[:4], data[-4:], data[:, :4], data[:, -4:] = 100, 100, 100, 100
    data[80:100, 80:100] = 100
    data[10:20, 10:20] = -1
    return OccupancyGrid(data, RES, (-3.0, -3.0))


@st.composite
def calls(draw: st.DrawFn, first: bool, category: str) -> dict:
    """One next_goal call: a panorama (always on the first) or feedback, maybe a map, maybe
    detections of the target (some close and confident enough to stop)."""
    call: dict = {"pose": draw(poses)}
    if first or draw(st.booleans()):
        call["panorama_values"] = np.array(draw(st.lists(unit, min_size=12, max_size=12)))
        if draw(st.booleans()):
            images = [[] for _ in range(DIRECTIONS)]
            images[draw(st.integers(0, 11))] = [
                Detection(
                    category,
                    draw(st.one_of(unit, st.floats(0.76, 1.0))),  # often above the threshold
                    draw(st.one_of(st.none(), st.floats(0.0, 3.0), st.floats(0.0, 1.0))),
                )
            ]
            call["detections"] = images
    if not first:
        call["feedback"] = draw(st.sampled_from([None, "reached", "infeasible", "timeout"]))
    if draw(st.booleans()):
        call["grid"] = room()
    return call


def outcome(state: SessionState, call: dict) -> tuple:
    call = dict(call)
    pose = call.pop("pose")
    try:
        d = state.step(pose, **call)
    except PolicyInputError as e:
        return ("error", e.code)
    return (d.action, d.node, d.direction, d.score, d.goals_xy.tobytes())


def test_a_stored_state_is_the_same_state_and_continues_identically() -> None:
    seen: Counter[str] = Counter()

    @settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(
        category=st.sampled_from(CATEGORIES),
        method=st.sampled_from(["vlv", "topological_exploration"]),
        seed=st.integers(0, 2**31 - 1),
        data=st.data(),
    )
    def round_trip(category: str, method: str, seed: int, data: st.DataObject) -> None:
        n = data.draw(st.integers(1, 4))
        script = [data.draw(calls(k == 0, category)) for k in range(n)]
        live = SessionState(SessionConfig.create(category, method=method, seed=seed))
        stored = live.to_bytes()
        results = []
        for call in script:
            restored = SessionState.from_bytes(stored)
            assert restored.to_bytes() == stored  # nothing lost or changed on the way
            results.append(outcome(live, call))
            assert outcome(restored, call) == results[-1]
            stored = restored.to_bytes()
            assert stored == live.to_bytes()
        nodes = len(live.graph)
        seen["two or more nodes"] += nodes >= 2
        seen["a map in the state"] += live.grid is not None
        seen["stopped"] += live.status == "stopped"
        seen["a refused call"] += any(r[0] == "error" for r in results)
        event(f"{nodes} nodes, status {live.status}")

    round_trip()
    print(f"session state: {dict(seen)}")
    assert seen["two or more nodes"] >= 6 and seen["a map in the state"] >= 10, seen
    assert seen["stopped"] >= 3, seen
