"""Hostile input against the app (in-process, as the server builds it): schema-valid numbers
the algorithms cannot take, poses beyond any house, images whose header hides their size, and
requests whose pixels add up.

Each case must be answered with a 4xx and the error envelope within BUDGET_S, the server must
answer /healthz after it, and a session's GET view and map.png must be unchanged by a refused
call.
"""

from __future__ import annotations

import base64
import time
from typing import Any

import cv2
import httpx
import numpy as np
import pytest

from client import OccupancyGrid, encode_grid, encode_image
from tests.service.inprocess import ReadyClient

BUDGET_S = 3.0
GRID = OccupancyGrid(np.zeros((40, 40), np.int8), 0.05, (0.0, 0.0))
VALUES = [0.1 * i for i in range(12)]


@pytest.fixture
def c(api: ReadyClient) -> ReadyClient:
    """The shared in-process app (tests/service/conftest.py)."""
    return api


def refused(
    c: httpx.Client, path: str, body: Any, status: int | None = None, code: str | None = None
) -> dict:
    """The error of a refused call: a 4xx (`status` if given) with the envelope (its code `code`
    if given) within BUDGET_S, and the server still healthy after it."""
    t0 = time.perf_counter()
    r = c.post(path, json=body)
    took = time.perf_counter() - t0
    assert 400 <= r.status_code < 500, (r.status_code, r.text[:300])
    if status is not None:
        assert r.status_code == status, r.text[:300]
    assert took < BUDGET_S, f"{path} took {took:.1f} s"
    error = r.json()["error"]
    assert set(error) == {"code", "message", "details"} and error["code"].isupper()
    if code is not None:
        assert error["code"] == code, error
    assert c.get("/healthz").status_code == 200
    return error


def plan(**kw: Any) -> dict[str, Any]:
    body = {"map": encode_grid(GRID), "start": {"x": 0.5, "y": 0.5}, "goal_xy": [1.5, 1.5]}
    return {**body, **kw}


@pytest.mark.parametrize("resolution", [5e-324, 1e-300, 1e-9, 1e-6, 0.0, -0.05, 1e6])
def test_plan_resolutions_no_robot_means(c: ReadyClient, resolution: float) -> None:
    grid = {**encode_grid(GRID), "resolution_m": resolution}
    error = refused(c, "/v1/plan", plan(map=grid, agent_radius_m=2.0), 422, "VALIDATION_ERROR")
    assert error["message"].startswith("map.resolution_m: "), error


@pytest.mark.parametrize(
    ("resolution", "options"),
    [
        (0.005, {"agent_radius_m": 2.0}),  # 400 cells of inflation
        (0.01, {"agent_radius_m": 0.6}),  # 60
        (0.001, {"agent_radius_m": 0.1}),  # 100
        (0.01, {"goal_tolerance_m": 10.0}),  # 1000 cells of goal search
    ],
)
def test_plan_cell_sizes_are_bounded(c: ReadyClient, resolution: float, options: dict) -> None:
    big = OccupancyGrid(np.zeros((512, 512), np.int8), resolution, (0.0, 0.0))
    body = {
        "map": encode_grid(big),
        "start": {"x": 0.1, "y": 0.1},
        "goal_xy": [0.2, 0.2],
        **options,
    }
    error = refused(c, "/v1/plan", body, 422)
    assert error["code"] == "RESOLUTION_TOO_FINE" and "coarser map" in error["message"]


@pytest.mark.parametrize("x", [1.7e308, -1e200, 1e5, -10_001.0])
def test_plan_coordinates_beyond_any_building(c: ReadyClient, x: float) -> None:
    bodies = {
        "start.": plan(start={"x": x, "y": 0.5}),
        "goal_xy.1: ": plan(goal_xy=[1.0, x]),
        "map.origin_xy.0: ": plan(map={**encode_grid(GRID), "origin_xy": [x, 0.0]}),
    }
    for field, body in bodies.items():
        error = refused(c, "/v1/plan", body, 422, "VALIDATION_ERROR")
        assert error["message"].startswith(field), error


@pytest.mark.parametrize(
    ("options", "code", "field"),
    [
        ({"map_resolution_m": 5e-324}, "VALIDATION_ERROR", "map_resolution_m"),
        ({"map_resolution_m": 1e-300}, "VALIDATION_ERROR", "map_resolution_m"),
        ({"map_resolution_m": 0.001, "agent_radius_m": 0.2}, "RESOLUTION_TOO_FINE", "body"),
        ({"lambdas": [1e300, 1.0, 1.0]}, "VALIDATION_ERROR", "lambdas.0"),
        ({"lambdas": [1.0, -1e7, 1.0]}, "VALIDATION_ERROR", "lambdas.1"),
    ],
)
def test_session_options_are_bounded(c: ReadyClient, options: dict, code: str, field: str) -> None:
    error = refused(c, "/v1/sessions", {"category": "bed", **options}, 422, code)
    assert error["message"].startswith(f"{field}: "), error


def snapshot(c: httpx.Client, sid: str) -> tuple[dict, bytes]:
    view = c.get(f"/v1/sessions/{sid}")
    png = c.get(f"/v1/sessions/{sid}/map.png")
    assert view.status_code == 200 and png.status_code == 200
    return view.json(), png.content


@pytest.mark.parametrize(
    "pose",
    [
        {"x": 1.7e308, "y": -1.7e308, "heading_rad": 0.0},
        {"x": 1e200, "y": 0.0, "heading_rad": 0.0},
        {"x": -1e200, "y": 0.0, "heading_rad": 0.0},
        {"x": 0.5, "y": 0.5, "heading_rad": 1e300},
        {"x": 50.0, "y": 0.5, "heading_rad": 0.0},  # a plausible number, off the map
    ],
)
def test_extreme_poses_leave_the_session_and_its_picture_intact(c: ReadyClient, pose: dict) -> None:
    sid = c.post("/v1/sessions", json={"category": "bed"}).json()["session_id"]
    first = {"pose": {"x": 0.5, "y": 0.5, "heading_rad": 0.0}, "map": encode_grid(GRID)}
    ok = c.post(f"/v1/sessions/{sid}/next_goal", json={**first, "panorama": {"values": VALUES}})
    assert ok.status_code == 200, ok.text
    before = snapshot(c, sid)
    body = {"pose": pose, "panorama": {"values": VALUES}}
    refused(c, f"/v1/sessions/{sid}/next_goal", body, 422)
    assert snapshot(c, sid) == before
    c.delete(f"/v1/sessions/{sid}")


def jpeg(height: int, width: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", np.zeros((height, width, 3), np.uint8))
    assert ok
    return buf.tobytes()


def b64(raw: bytes) -> str:
    return base64.b64encode(raw).decode()


def with_fill_before_sof(raw: bytes, fill: int) -> bytes:
    """The same JPEG with `fill` extra 0xFF bytes before its frame header (legal padding)."""
    at = raw.index(b"\xff\xc0")
    return raw[:at] + b"\xff" * fill + raw[at:]


@pytest.mark.parametrize("fill", [1, 2, 7])
def test_a_padded_jpeg_header_still_counts(c: ReadyClient, fill: int) -> None:
    big = with_fill_before_sof(jpeg(6000, 6000), fill)
    small = with_fill_before_sof(jpeg(64, 48), fill)
    error = refused(c, "/v1/value", {"images": [b64(big)]}, 413)
    assert error["code"] == "IMAGE_TOO_LARGE" and error["details"]["height"] == 6000
    # Padding alone is fine: the padded JPEG is valued as the same JPEG without it.
    r = c.post("/v1/value", json={"images": [b64(small)]})
    plain = c.post("/v1/value", json={"images": [b64(jpeg(64, 48))]})
    assert (r.status_code, plain.status_code) == (200, 200), (r.text[:300], plain.text[:300])
    assert len(r.json()["values"]) == 1
    assert r.json()["values"] == plain.json()["values"]


def test_an_image_whose_size_cannot_be_read_is_refused(c: ReadyClient) -> None:
    raw = jpeg(64, 64)
    at = raw.index(b"\xff\xc0")
    no_frame = raw[:at] + b"\xff\xda" + raw[at + 2 :]  # a scan before any frame header
    png = base64.b64decode(encode_image(np.zeros((8, 8, 3), np.uint8)))
    no_ihdr = png[:12] + b"JUNK" + png[16:]
    for raw_image in (no_frame, no_ihdr, b"\xff\xd8\xff"):
        error = refused(c, "/v1/value", {"images": [b64(raw_image)]}, 422)
        assert error["code"] == "INVALID_IMAGE"


@pytest.mark.parametrize(("count", "side"), [(20, 1024), (64, 600), (40, 700)])
def test_pixels_per_request_are_bounded(c: ReadyClient, count: int, side: int) -> None:
    image = b64(jpeg(side, side))
    error = refused(c, "/v1/value", {"images": [image] * count}, 413)
    assert error["code"] == "IMAGES_TOO_LARGE"
    assert error["details"]["pixels"] == count * side * side
