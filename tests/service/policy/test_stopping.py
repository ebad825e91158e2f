"""Policy Stop's boundaries: a detection stops the agent only with a score above the threshold
(not at it), a known finite distance (not None, not NaN) and a distance below d_c (not at it);
the session stops on exactly the same detections, and calibrate's replay uses the same rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from client.detections import Detection
from client.vocabulary import DIRECTIONS, STOP_SCORE_THRESHOLD
from service.policy.high_level import SessionConfig, SessionState
from service.policy.stopping import should_stop
from sim_runner.calibrate import replay
from tests.sim_runner.test_calibrate import record, step

D_C = 1.2
ABOVE = math.nextafter(STOP_SCORE_THRESHOLD, 1.0)
BELOW = math.nextafter(D_C, 0.0)
CASES = [
    # (score, distance, stops)
    (ABOVE, BELOW, True),  # the closest to both bounds that still stops
    (STOP_SCORE_THRESHOLD, BELOW, False),  # a score of exactly the threshold
    (ABOVE, D_C, False),  # exactly the stop distance
    (ABOVE, None, False),  # no depth
    (ABOVE, math.nan, False),  # depth gave NaN
    (ABOVE, math.inf, False),
    (1.0, 0.0, True),
]


@pytest.mark.parametrize(("score", "distance", "stops"), CASES)
def test_should_stop_at_its_boundaries(score: float, distance: float | None, stops: bool) -> None:
    seen = [[] for _ in range(DIRECTIONS)]
    seen[5] = [Detection("chair", 0.99, 0.1), Detection("toilet", score, distance)]
    hit = should_stop(seen, "toilet", D_C)
    assert (hit is not None) == stops
    if stops:
        assert hit == (5, Detection("toilet", score, distance))


@pytest.mark.parametrize(("score", "distance", "stops"), CASES)
def test_a_session_stops_on_the_same_detections(
    score: float, distance: float | None, stops: bool
) -> None:
    state = SessionState(SessionConfig.create("toilet", stop_distance_m=D_C, seed=1))
    seen = [[] for _ in range(DIRECTIONS)]
    seen[3] = [Detection("toilet", score, distance)]
    decision = state.step((0.0, 0.0, 0.0), panorama_values=np.zeros(DIRECTIONS), detections=seen)
    assert (decision.action == "stop") == stops, decision.action
    assert (state.status == "stopped") == stops
    if stops:
        assert (decision.direction, decision.score) == (3, score)


@pytest.mark.parametrize(("score", "distance", "stops"), CASES)
def test_calibrate_replays_the_same_rule(score: float, distance: float | None, stops: bool) -> None:
    r = record("toilet", [step(4.0, 0.5, (score, distance))], shortest=4.0)
    assert replay(r, D_C) == ((True, 1.0) if stops else (False, 0.0))
