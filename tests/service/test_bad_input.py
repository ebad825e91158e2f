"""Malformed requests: each is a 4xx with the error envelope and a useful code; never a 5xx.

In-process (the app the server builds with tests.service.inprocess.TEST_ENV); what depends on
the HTTP server itself (a body's length, chunked bodies, raw bytes on the wire) is checked
against a real uvicorn server in tests/e2e/test_bad_input_over_http.py.
"""

from __future__ import annotations

import base64
import io
import json
from typing import Any

import cv2
import httpx
import numpy as np
import pytest

from client import OccupancyGrid, encode_grid, encode_image
from tests.service.inprocess import ReadyClient

PNG = encode_image(np.full((32, 32, 3), 128, np.uint8))
GRID = OccupancyGrid(np.zeros((40, 40), np.int8), 0.05, (0.0, 0.0))


def plan_body(**overrides: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "map": encode_grid(GRID, "png"),
        "start": {"x": 0.5, "y": 0.5, "heading_rad": 0.0},
        "goal_xy": [1.5, 1.5],
    }
    body.update(overrides)
    return body


def grid_with(**fields: Any) -> dict[str, Any]:
    return {**encode_grid(GRID, "png"), **fields}


def npy_b64(arr: np.ndarray) -> str:
    out = io.BytesIO()
    np.save(out, arr)
    return base64.b64encode(out.getvalue()).decode()


def png_b64(arr: np.ndarray) -> str:
    ok, buf = cv2.imencode(".png", arr)
    assert ok
    return base64.b64encode(buf.tobytes()).decode()


TRUNCATED_PNG = base64.b64encode(base64.b64decode(PNG)[:60]).decode()
GARBAGE_PNG = base64.b64encode(b"\x89PNG\r\n\x1a\n" + b"\x00" * 200).decode()

CASES: list[tuple[str, str, Any, int, str]] = [
    # (name, route, body (dict, or str sent verbatim), status, code)
    ("invalid base64", "/v1/value", {"images": ["not base64!!"]}, 422, "INVALID_BASE64"),
    ("truncated png", "/v1/value", {"images": [TRUNCATED_PNG]}, 422, "INVALID_IMAGE"),
    ("png header, garbage", "/v1/value", {"images": [GARBAGE_PNG]}, 422, "INVALID_IMAGE"),
    (
        "not an image",
        "/v1/value",
        {"images": [base64.b64encode(b"hello").decode()]},
        422,
        "INVALID_IMAGE",
    ),
    ("second image bad", "/v1/value", {"images": [PNG, "%%%"]}, 422, "INVALID_BASE64"),
    ("empty image list", "/v1/value", {"images": []}, 422, "VALIDATION_ERROR"),
    ("too many images", "/v1/value", {"images": [PNG] * 65}, 422, "TOO_MANY_IMAGES"),
    (
        "image too large",
        "/v1/value",
        {"images": [encode_image(np.zeros((4, 1100, 3), np.uint8))]},
        413,
        "IMAGE_TOO_LARGE",
    ),
    ("images not a list", "/v1/value", {"images": PNG}, 422, "VALIDATION_ERROR"),
    ("images of numbers", "/v1/value", {"images": [1, 2]}, 422, "VALIDATION_ERROR"),
    ("pixel arrays", "/v1/value", {"images": [[[0, 0, 0]]]}, 422, "VALIDATION_ERROR"),
    ("missing field", "/v1/value", {}, 422, "VALIDATION_ERROR"),
    ("unknown field", "/v1/value", {"images": [PNG], "extra": 1}, 422, "VALIDATION_ERROR"),
    ("invalid json", "/v1/value", '{"images": [', 422, "INVALID_JSON"),
    ("json not an object", "/v1/value", "[1, 2]", 422, "VALIDATION_ERROR"),
    (
        "zero resolution",
        "/v1/plan",
        plan_body(map=grid_with(resolution_m=0)),
        422,
        "VALIDATION_ERROR",
    ),
    (
        "negative resolution",
        "/v1/plan",
        plan_body(map=grid_with(resolution_m=-0.05)),
        422,
        "VALIDATION_ERROR",
    ),
    (
        "string resolution",
        "/v1/plan",
        plan_body(map=grid_with(resolution_m="fine")),
        422,
        "VALIDATION_ERROR",
    ),
    (
        "NaN resolution",
        "/v1/plan",
        json.dumps(plan_body(map=grid_with(resolution_m=float("nan")))),
        422,
        "VALIDATION_ERROR",
    ),
    (
        "NaN start",
        "/v1/plan",
        json.dumps(plan_body(start={"x": float("nan"), "y": 0.5, "heading_rad": 0.0})),
        422,
        "VALIDATION_ERROR",
    ),
    (
        "infinite goal",
        "/v1/plan",
        json.dumps(plan_body(goal_xy=[float("inf"), 1.0])),
        422,
        "VALIDATION_ERROR",
    ),
    (
        "infinite origin",
        "/v1/plan",
        json.dumps(plan_body(map=grid_with(origin_xy=[0.0, float("-inf")]))),
        422,
        "VALIDATION_ERROR",
    ),
    ("goal of 3 numbers", "/v1/plan", plan_body(goal_xy=[1.0, 1.0, 1.0]), 422, "VALIDATION_ERROR"),
    ("goal and goals", "/v1/plan", plan_body(goals_xy=[[1.0, 1.0]]), 422, "VALIDATION_ERROR"),
    (
        "no goal",
        "/v1/plan",
        {k: v for k, v in plan_body().items() if k != "goal_xy"},
        422,
        "VALIDATION_ERROR",
    ),
    ("bad unknown policy", "/v1/plan", plan_body(unknown="maybe"), 422, "VALIDATION_ERROR"),
    ("negative radius", "/v1/plan", plan_body(agent_radius_m=-1), 422, "VALIDATION_ERROR"),
    ("bad encoding", "/v1/plan", plan_body(map=grid_with(encoding="bmp")), 422, "VALIDATION_ERROR"),
    ("map base64", "/v1/plan", plan_body(map=grid_with(data="@@@")), 422, "INVALID_BASE64"),
    (
        "map not png",
        "/v1/plan",
        plan_body(map=grid_with(data=PNG[:8] + "AAAA")),
        422,
        "INVALID_MAP",
    ),
    (
        "map png values",
        "/v1/plan",
        plan_body(map=grid_with(data=png_b64(np.full((8, 8), 150, np.uint8)))),
        422,
        "INVALID_MAP",
    ),
    (
        "map png colour",
        "/v1/plan",
        plan_body(map=grid_with(data=png_b64(np.zeros((8, 8, 3), np.uint8)))),
        422,
        "INVALID_MAP",
    ),
    (
        "map npy float",
        "/v1/plan",
        plan_body(map=grid_with(encoding="npy", data=npy_b64(np.zeros((8, 8))))),
        422,
        "INVALID_MAP",
    ),
    (
        "map npy 3-D",
        "/v1/plan",
        plan_body(map=grid_with(encoding="npy", data=npy_b64(np.zeros((2, 8, 8), np.int8)))),
        422,
        "INVALID_MAP",
    ),
    (
        "map npy range",
        "/v1/plan",
        plan_body(map=grid_with(encoding="npy", data=npy_b64(np.full((8, 8), -5, np.int8)))),
        422,
        "INVALID_MAP",
    ),
    (
        "map npy garbage",
        "/v1/plan",
        plan_body(map=grid_with(encoding="npy", data=base64.b64encode(b"xyz").decode())),
        422,
        "INVALID_MAP",
    ),
    (
        "map too many cells",
        "/v1/plan",
        plan_body(map=encode_grid(OccupancyGrid(np.zeros((1001, 1000), np.int8), 0.05))),
        413,
        "GRID_TOO_LARGE",
    ),
    # JSON's types are not converted: true is no number (nor 1), 1 no boolean, "1.5" no number.
    ("true as an integer", "/v1/sessions", {"category": "bed", "k": True}, 422, "VALIDATION_ERROR"),
    ("true as a seed", "/v1/sessions", {"category": "bed", "seed": True}, 422, "VALIDATION_ERROR"),
    (
        "true as a number",
        "/v1/sessions",
        {"category": "bed", "agent_radius_m": True},
        422,
        "VALIDATION_ERROR",
    ),
    (
        "true as a coordinate",
        "/v1/plan",
        plan_body(start={"x": True, "y": 0.5, "heading_rad": 0.0}),
        422,
        "VALIDATION_ERROR",
    ),
    (
        "1 as a boolean",
        "/v1/sessions",
        {"category": "bed", "policy_stop": 1},
        422,
        "VALIDATION_ERROR",
    ),
    ("a string as a number", "/v1/plan", plan_body(goal_xy=["1.5", 1.5]), 422, "VALIDATION_ERROR"),
]


@pytest.mark.parametrize(
    ("route", "body", "status", "code"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_bad_input_gets_the_envelope(
    api: ReadyClient, route: str, body: Any, status: int, code: str
) -> None:
    assert_refused(api, route, body, status, code)


def assert_refused(c: httpx.Client, route: str, body: Any, status: int, code: str) -> None:
    """POST body (a dict as JSON, a str verbatim) to route: status, the envelope with code, and
    the server still healthy after it."""
    if isinstance(body, str):
        r = c.post(route, content=body, headers={"content-type": "application/json"})
    else:
        r = c.post(route, json=body)
    assert r.status_code == status, r.text
    err = r.json()["error"]
    assert err["code"] == code, err
    assert isinstance(err["message"], str) and len(err["message"]) > 5
    assert c.get("/healthz").status_code == 200


@pytest.mark.parametrize(
    ("method", "route", "status", "code"),
    [
        ("GET", "/v1/nowhere", 404, "NOT_FOUND"),
        ("GET", "/v1/value", 405, "METHOD_NOT_ALLOWED"),
        ("DELETE", "/v1/plan", 405, "METHOD_NOT_ALLOWED"),
    ],
)
def test_unknown_routes_and_methods(
    api: ReadyClient, method: str, route: str, status: int, code: str
) -> None:
    r = api.request(method, route)
    assert r.status_code == status
    assert r.json()["error"]["code"] == code
