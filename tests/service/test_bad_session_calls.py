"""Bad session calls, in-process (the app the server builds with tests.service.inprocess's
TEST_ENV): each is a 4xx with a code, and a session a bad call was sent to is unchanged by it
and answers as a twin that never saw it."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import httpx
import numpy as np
import pytest

from client import Client, OccupancyGrid, encode_grid, encode_image
from tests.service.inprocess import TEST_ENV, AppTransport, ReadyClient

RES = 0.05


def house() -> OccupancyGrid:
    """12 x 8 m, origin (-2, -2): two rooms joined by a 1.2 m door, furniture in one."""
    data = np.zeros((160, 240), np.int8)
    data[:3, :] = data[-3:, :] = data[:, :3] = data[:, -3:] = 100
    data[:, 118:121] = 100
    data[60:84, 118:121] = 0  # the door, y in [1, 2.2)
    data[100:130, 170:200] = 100  # a table
    data[:, 200:] = np.where(data[:, 200:] == 0, -1, data[:, 200:])  # unexplored east end
    return OccupancyGrid(data, RES, (-2.0, -2.0))


def panorama_values(seed: int) -> list[float]:
    return np.random.default_rng(seed).uniform(0, 1, 12).round(6).tolist()


@pytest.fixture(scope="module")
def c(api: ReadyClient) -> Iterator[Client]:
    """The project's client, on the in-process app."""
    with Client("http://testserver", transport=AppTransport(api)) as client:
        yield client


def raw_next_goal(api: ReadyClient, sid: str, body: Any) -> httpx.Response:
    if isinstance(body, str):
        return api.post(
            f"/v1/sessions/{sid}/next_goal",
            content=body,
            headers={"content-type": "application/json"},
        )
    return api.post(f"/v1/sessions/{sid}/next_goal", json=body)


POSE = {"x": 0.5, "y": 0.2, "heading_rad": 0.0}
OTHER_RES = OccupancyGrid(np.zeros((40, 40), np.int8), 0.1, (-2.0, -2.0))
BAD_CALLS: list[tuple[str, Any, int, str]] = [
    ("11 values", {"pose": POSE, "panorama": {"values": [0.1] * 11}}, 422, "INVALID_PANORAMA"),
    ("13 images", {"pose": POSE, "panorama": {"images": ["AAAA"] * 13}}, 422, "INVALID_PANORAMA"),
    (
        "NaN pose",
        '{"pose": {"x": NaN, "y": 0, "heading_rad": 0}, "feedback": "infeasible"}',
        422,
        "VALIDATION_ERROR",
    ),
    ("pose missing heading", {"pose": {"x": 0.0, "y": 0.0}}, 422, "VALIDATION_ERROR"),
    (
        "NaN value",
        '{"pose": {"x": 0, "y": 0, "heading_rad": 0}, "panorama": {"values": '
        "[NaN,0,0,0,0,0,0,0,0,0,0,0]}}",
        422,
        "VALIDATION_ERROR",
    ),
    (
        "other resolution",
        {"pose": POSE, "feedback": "infeasible", "map": encode_grid(OTHER_RES)},
        422,
        "MAP_RESOLUTION_MISMATCH",
    ),
    (
        "pose off the map",
        {"pose": {"x": 50.0, "y": 0.0, "heading_rad": 0.0}, "feedback": "infeasible"},
        422,
        "POSE_OUTSIDE_MAP",
    ),
    ("reached without panorama", {"pose": POSE, "feedback": "reached"}, 422, "PANORAMA_REQUIRED"),
    (
        "11 detection lists",
        {"pose": POSE, "panorama": {"values": [0.1] * 12}, "detections": [[]] * 11},
        422,
        "INVALID_DETECTIONS",
    ),
    (
        "detection score 2",
        {
            "pose": POSE,
            "panorama": {"values": [0.1] * 12},
            "detections": [[{"category": "bed", "score": 2.0}]] + [[]] * 11,
        },
        422,
        "VALIDATION_ERROR",
    ),
    ("bad feedback", {"pose": POSE, "feedback": "lost"}, 422, "VALIDATION_ERROR"),
    (
        "both panorama kinds",
        {"pose": POSE, "panorama": {"values": [0.0] * 12, "images": []}},
        422,
        "VALIDATION_ERROR",
    ),
    ("bad image", {"pose": POSE, "panorama": {"images": ["!!"] * 12}}, 422, "INVALID_BASE64"),
    (
        "bad map",
        {
            "pose": POSE,
            "feedback": "infeasible",
            "map": {"encoding": "png", "data": "AAAA", "resolution_m": 0.05, "origin_xy": [0, 0]},
        },
        422,
        "INVALID_MAP",
    ),
]


@pytest.mark.parametrize(
    ("body", "status", "code"), [b[1:] for b in BAD_CALLS], ids=[b[0] for b in BAD_CALLS]
)
def test_bad_next_goal_leaves_the_session_unchanged(
    c: Client, api: ReadyClient, body: Any, status: int, code: str
) -> None:
    sid = c.create_session("bed", seed=2)
    c.next_goal(sid, (0.0, 0.0, 0.0), values=panorama_values(1), grid=house())
    before = c.session(sid)
    r = raw_next_goal(api, sid, body)
    assert r.status_code == status, r.text
    assert r.json()["error"]["code"] == code
    assert c.session(sid) == before
    # And it still answers exactly as a session that never saw the bad call.
    twin = c.create_session("bed", seed=2)
    c.next_goal(twin, (0.0, 0.0, 0.0), values=panorama_values(1), grid=house())
    a = c.next_goal(sid, (0.3, 0.1, 0.0), feedback="infeasible")
    b = c.next_goal(twin, (0.3, 0.1, 0.0), feedback="infeasible")
    assert (a.node, a.direction) == (b.node, b.direction)
    np.testing.assert_array_equal(a.goals_xy, b.goals_xy)


@pytest.mark.parametrize(
    ("body", "code"),
    [
        ({"category": "sofa"}, "UNKNOWN_CATEGORY"),
        ({"category": "bed", "method": "random"}, "VALIDATION_ERROR"),
        ({"category": "bed", "lambdas": [1, 1]}, "VALIDATION_ERROR"),
        ({"category": "bed", "distance_range_m": [2.0, 1.0]}, "INVALID_SESSION_CONFIG"),
        ({"category": "bed", "k": 0}, "VALIDATION_ERROR"),
        ({"category": "bed", "stop_distance_m": -1}, "VALIDATION_ERROR"),
        ({}, "VALIDATION_ERROR"),
    ],
)
def test_bad_session_create(api: ReadyClient, body: dict, code: str) -> None:
    r = api.post("/v1/sessions", json=body)
    assert r.status_code == 422 and r.json()["error"]["code"] == code


def test_session_id_from_nowhere(api: ReadyClient) -> None:
    r = raw_next_goal(api, "made-up-id", {"pose": POSE, "panorama": {"values": [0.0] * 12}})
    assert r.status_code == 404 and r.json()["error"]["code"] == "SESSION_NOT_FOUND"


def test_next_goal_images_and_maps_over_the_limits_are_413(api: ReadyClient) -> None:
    side = int(TEST_ENV["VLV_MAX_IMAGE_SIDE"])
    cells = int(TEST_ENV["VLV_MAX_GRID_CELLS"])
    sid = api.post("/v1/sessions", json={"category": "bed"}).json()["session_id"]
    png = encode_image(np.full((32, 32, 3), 128, np.uint8))
    big_image = encode_image(np.zeros((4, side + 1, 3), np.uint8))
    big_grid = OccupancyGrid(np.zeros((cells // 1000 + 1, 1000), np.int8), 0.05)
    pose = {"x": 0.0, "y": 0.0, "heading_rad": 0.0}
    bodies = [
        ({"pose": pose, "panorama": {"images": [png] * 11 + [big_image]}}, "IMAGE_TOO_LARGE"),
        (
            {"pose": pose, "panorama": {"values": [0.0] * 12}, "map": encode_grid(big_grid)},
            "GRID_TOO_LARGE",
        ),
    ]
    for body, code in bodies:
        r = api.post(f"/v1/sessions/{sid}/next_goal", json=body)
        assert r.status_code == 413, r.text
        assert r.json()["error"]["code"] == code
    view = api.get(f"/v1/sessions/{sid}").json()
    assert view["nodes"] == [] and view["calls"] == 0
    api.delete(f"/v1/sessions/{sid}")
