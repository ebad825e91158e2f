"""The live view's data and pages, in-process (TestClient); the browser test is in tests/e2e.

GET /v1/sessions lists the caller's sessions only; GET /v1/sessions/{id}/live carries every
direction's score and its terms, the planned path and the map, with an ETag that turns polls
into 304s until the session changes; the pages are open, hold no data and load nothing from
another host.
"""

from __future__ import annotations

import base64
import io
import re
import time
from collections.abc import Iterator
from typing import Any

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from client import OccupancyGrid, encode_grid, encode_image
from client.vocabulary import DIRECTIONS
from service.api.routes import view as view_routes
from service.app import create_app
from service.config import Settings
from service.live_view import live_view, map_image
from service.pictures.thumbnails import THUMBNAIL_SIDE_PX, panorama_thumbnails
from service.policy import SessionConfig, SessionState
from service.policy.high_level import Decision

KEYS = ("viewer-a", "viewer-b")
POSE = {"x": 0.0, "y": 0.0, "heading_rad": 0.0}


def auth(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


def room_grid() -> OccupancyGrid:
    """A 4 m x 4 m room around the origin, walls on its border, a pillar right of centre."""
    cells = np.zeros((80, 80), np.int8)
    cells[[0, -1], :] = 100
    cells[:, [0, -1]] = 100
    cells[30:50, 50:56] = 100
    cells[60:, 60:] = -1  # a corner not seen yet
    return OccupancyGrid(cells, 0.05, (-2.0, -2.0))


def panorama(seed: int) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    return {"values": rng.uniform(0.0, 1.0, DIRECTIONS).round(3).tolist()}


@pytest.fixture(scope="module")
def c() -> Iterator[TestClient]:
    settings = Settings(
        untrained=True, untrained_input_size=32, torch_threads=1, api_keys=",".join(KEYS)
    )
    with TestClient(create_app(settings)) as client:
        yield client


def create(c: TestClient, key: str, category: str = "bed") -> str:
    r = c.post("/v1/sessions", json={"category": category}, headers=auth(key))
    assert r.status_code == 201, r.text
    return r.json()["session_id"]


def step(c: TestClient, sid: str, key: str, x: float, seed: int) -> dict[str, Any]:
    body = {
        "pose": {**POSE, "x": x},
        "panorama": panorama(seed),
        "map": encode_grid(room_grid()),
    }
    r = c.post(f"/v1/sessions/{sid}/next_goal", json=body, headers=auth(key))
    assert r.status_code == 200, r.text
    return r.json()


def live(c: TestClient, sid: str, key: str, **headers: str) -> Any:
    return c.get(f"/v1/sessions/{sid}/live", headers={**auth(key), **headers})


def test_the_list_holds_only_the_callers_sessions_newest_first(c: TestClient) -> None:
    mine = [create(c, "viewer-a", "bed"), create(c, "viewer-a", "toilet")]
    theirs = create(c, "viewer-b", "chair")
    step(c, mine[0], "viewer-a", 0.0, 1)  # now the most recently used
    listed = c.get("/v1/sessions", headers=auth("viewer-a")).json()
    ids = [s["session_id"] for s in listed["sessions"]]
    assert ids[:2] == [mine[0], mine[1]] and theirs not in ids
    first = listed["sessions"][0]
    assert (first["category"], first["method"], first["status"]) == ("bed", "vlv", "active")
    assert (first["nodes"], first["calls"]) == (1, 1)
    assert first["created"] <= first["last_used"]
    assert listed["count"] == len(ids)
    other = c.get("/v1/sessions", headers=auth("viewer-b")).json()
    assert [s["session_id"] for s in other["sessions"]] == [theirs]
    limited = c.get("/v1/sessions?limit=1", headers=auth("viewer-a")).json()
    assert [s["session_id"] for s in limited["sessions"]] == [mine[0]]
    for bad in ("0", "501", "x"):
        r = c.get(f"/v1/sessions?limit={bad}", headers=auth("viewer-a"))
        assert r.status_code == 422 and r.json()["error"]["code"] == "VALIDATION_ERROR", bad
    assert c.get("/v1/sessions").status_code == 401


def test_a_listed_sessions_summary_is_read_once_per_change(
    c: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    read = []

    def counting(raw: bytes) -> dict:  # the real summary, counted
        read.append(1)
        return real(raw)

    real = SessionState.summary
    monkeypatch.setattr(SessionState, "summary", staticmethod(counting))
    sid = create(c, "viewer-a", "couch")

    def mine() -> dict:
        listed = c.get("/v1/sessions", headers=auth("viewer-a")).json()["sessions"]
        return next(s for s in listed if s["session_id"] == sid)

    assert mine()["calls"] == 0
    before = len(read)
    assert mine()["calls"] == 0 and len(read) == before  # polled again: nothing read
    step(c, sid, "viewer-a", 0.0, 8)
    assert mine()["calls"] == 1 and mine()["nodes"] == 1  # the change is seen at once


def test_live_carries_the_graph_scores_terms_path_and_map(c: TestClient) -> None:
    sid = create(c, "viewer-a")
    first = step(c, sid, "viewer-a", 0.0, 2)
    view = live(c, sid, "viewer-a").json()
    assert (view["status"], view["calls"], len(view["nodes"])) == ("active", 1, 1)
    assert view["pose"] == [0.0, 0.0, 0.0] and view["trail"] == [[0.0, 0.0]]
    assert view["goals"] == first["goals_xy"] and view["last"]["action"] == "goal"
    assert len(view["directions"]) == DIRECTIONS
    popped = [d for d in view["directions"] if not d["open"]]
    assert [(d["node"], d["direction"]) for d in popped] == [(first["node"], first["direction"])]
    assert popped[0]["score"] is None
    for d in view["directions"]:
        total = d["value"] + d["detection"] + d["spatial"]
        if d["open"]:
            assert d["score"] == pytest.approx(total, abs=1e-12)
        assert d["value"] == panorama(2)["values"][d["direction"]]  # lambda1 = 1 (vlv)
    session = c.get(f"/v1/sessions/{sid}", headers=auth("viewer-a")).json()
    scores = [s for s in session["nodes"][0]["scores"]]
    assert [d["score"] for d in view["directions"]] == scores  # the heap's own ranking
    assert view["path_note"] is None and len(view["path"]) >= 2
    assert view["path"][0] == pytest.approx([0.0, 0.0], abs=0.05)
    goals = np.asarray(view["goals"])
    assert np.hypot(*(goals - view["path"][-1]).T).min() < 0.3  # it leads to a goal
    image = view["map"]["image"]
    png = cv2.imdecode(np.frombuffer(base64.b64decode(image["png"]), np.uint8), 0)
    assert png.shape == (image["height_px"], image["width_px"]) == (80, 80)
    assert png[0, 0] < png[10, 10]  # the wall is darker than the floor
    assert png[70, 70] not in (png[0, 0], png[10, 10])  # unknown is its own grey


def photos(seed: int, shape: tuple[int, int] = (120, 160)) -> list[np.ndarray]:
    """12 textured RGB images, each its own, as a camera might send."""
    rng = np.random.default_rng(seed)
    base = cv2.resize(rng.integers(0, 255, (12, 16, 3), np.uint8), shape[::-1])
    return [np.roll(base, 10 * i, axis=1) for i in range(DIRECTIONS)]


def jpeg(text: str) -> np.ndarray:
    raw = base64.b64decode(text)
    assert raw[:2] == b"\xff\xd8"  # a JPEG, as the page's data:image/jpeg address says
    return cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)


def test_live_shows_the_newest_panoramas_thumbnails_values_and_counters(c: TestClient) -> None:
    deadline = time.monotonic() + 60
    while c.get("/readyz").status_code != 200:  # the images need the value model
        assert time.monotonic() < deadline, "the model did not load"
        time.sleep(0.05)
    sid = create(c, "viewer-a")
    images = photos(1)
    body = {"pose": POSE, "panorama": {"images": [encode_image(i) for i in images]}}
    r = c.post(f"/v1/sessions/{sid}/next_goal", json=body, headers=auth("viewer-a"))
    assert r.status_code == 200, r.text
    view = live(c, sid, "viewer-a").json()
    pano = view["panorama"]
    assert pano["node"] == 0 and len(pano["jpegs"]) == DIRECTIONS
    session = c.get(f"/v1/sessions/{sid}", headers=auth("viewer-a")).json()
    assert pano["values"] == session["nodes"][0]["values"]
    assert pano["detections"] == session["nodes"][0]["detections"]
    for text, image in zip(pano["jpegs"], images, strict=True):
        small = jpeg(text)[:, :, ::-1]
        assert small.shape == (48, 64, 3)  # the longer side at THUMBNAIL_SIDE_PX
        like = cv2.resize(image, (64, 48), interpolation=cv2.INTER_AREA)
        assert np.abs(small.astype(int) - like).mean() < 12  # the image itself, made small
    assert view["travelled_m"] == 0.0
    assert view["created"] <= view["last_used"]
    moved = {"pose": {**POSE, "x": 0.3}, "panorama": panorama(9)}  # values, no images
    c.post(f"/v1/sessions/{sid}/next_goal", json=moved, headers=auth("viewer-a"))
    moved["pose"]["y"] = 0.4
    c.post(f"/v1/sessions/{sid}/next_goal", json={"pose": moved["pose"]}, headers=auth("viewer-a"))
    view = live(c, sid, "viewer-a").json()
    assert view["panorama"]["node"] == 1 and view["panorama"]["jpegs"] == []  # not node 0's
    assert view["panorama"]["values"] == panorama(9)["values"]
    assert view["travelled_m"] == pytest.approx(0.7)
    assert view["calls"] == 3 and view["last_used"] > view["created"]


def test_the_thumbnails_are_small_kept_for_the_newest_node_only_and_round_trip() -> None:
    state = SessionState(SessionConfig.create("bed"))
    plain = SessionState(SessionConfig.create("bed"))
    grown = []
    for n in range(4):
        thumbs = panorama_thumbnails(photos(n, (480, 640)))
        assert all(len(t) < 3000 for t in thumbs)
        values = np.linspace(0, 1, DIRECTIONS)
        state.step((0.5 * n, 0.0, 0.0), panorama_values=values, grid=room_grid(), thumbnails=thumbs)
        plain.step((0.5 * n, 0.0, 0.0), panorama_values=values, grid=room_grid())
        grown.append(len(state.to_bytes()) - len(plain.to_bytes()))
    assert max(grown) < DIRECTIONS * 3000 and max(grown) - min(grown) < 3000  # no per-node growth
    back = SessionState.from_bytes(state.to_bytes())
    assert back.thumbnails == thumbs and back.thumbnails_node == 3
    assert jpeg(base64.b64encode(thumbs[0]).decode()).shape == (48, THUMBNAIL_SIDE_PX, 3)


def test_a_session_stored_before_thumbnails_still_loads() -> None:
    state = SessionState(SessionConfig.create("bed"))
    state.step((0.0, 0.0, 0.0), panorama_values=np.linspace(0, 1, DIRECTIONS))
    with np.load(io.BytesIO(state.to_bytes())) as z:
        arrays = {k: z[k] for k in z.files if not k.startswith("thumbnail")}
    out = io.BytesIO()
    np.savez(out, **arrays)
    old = SessionState.from_bytes(out.getvalue())
    assert old.thumbnails == [] and live_view(old, "s", "v")["panorama"]["jpegs"] == []


@pytest.mark.parametrize(
    "forged",
    [
        {"thumbnail_sizes": np.array([5, 5])},  # more than the bytes stored
        {"thumbnail_sizes": np.array([-1, 3])},
        {"thumbnail_sizes": np.ones(13, np.int64)},  # more images than a panorama has
        {"thumbnails": np.array([0.5, 1.0])},  # not bytes
        {"thumbnails_node": np.array([1, 2])},
        {"thumbnails": np.frombuffer(b"<svg>", np.uint8), "thumbnail_sizes": np.array([5])},
    ],
)
def test_forged_thumbnails_are_refused(forged: dict[str, np.ndarray]) -> None:
    state = SessionState(SessionConfig.create("bed"))
    thumbs = panorama_thumbnails(photos(0)[:1])
    state.step((0.0, 0.0, 0.0), panorama_values=np.zeros(DIRECTIONS), thumbnails=thumbs)
    with np.load(io.BytesIO(state.to_bytes())) as z:
        arrays = {k: z[k] for k in z.files}
    out = io.BytesIO()
    np.savez(out, **{**arrays, **forged})
    with pytest.raises(ValueError) as refused:  # StateUnreadable, where the store wraps it
        SessionState.from_bytes(out.getvalue())
    assert "thumbnail" in str(refused.value.__cause__ or refused.value)


def test_polls_get_304_until_the_session_changes(c: TestClient) -> None:
    sid = create(c, "viewer-a")
    step(c, sid, "viewer-a", 0.0, 3)
    r = live(c, sid, "viewer-a")
    etag = r.headers["etag"]
    assert r.json()["version"] == etag
    again = live(c, sid, "viewer-a", **{"If-None-Match": etag})
    assert again.status_code == 304 and again.headers["etag"] == etag and not again.content
    c.get(f"/v1/sessions/{sid}/live", headers=auth("viewer-a"))  # a viewer's read is no use
    assert live(c, sid, "viewer-a", **{"If-None-Match": etag}).status_code == 304
    step(c, sid, "viewer-a", 0.2, 4)
    changed = live(c, sid, "viewer-a", **{"If-None-Match": etag})
    assert changed.status_code == 200 and changed.headers["etag"] != etag
    assert changed.json()["calls"] == 2 and len(changed.json()["nodes"]) == 2


def test_a_view_is_drawn_once_per_change_however_often_it_is_polled(
    c: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    drawn = []

    def counting(*args: Any) -> dict:  # the real drawing, counted
        drawn.append(args[1].session_id)
        return real(*args)

    real = view_routes._live
    monkeypatch.setattr(view_routes, "_live", counting)
    sid = create(c, "viewer-a")
    step(c, sid, "viewer-a", 0.0, 6)
    bodies = [live(c, sid, "viewer-a").content for _ in range(3)]  # no If-None-Match
    assert bodies[0] == bodies[1] == bodies[2] and drawn == [sid]
    for known in ("ab", "cd", "0123"):  # nor does any map_version a caller names
        r = c.get(f"/v1/sessions/{sid}/live?map_version={known}", headers=auth("viewer-a"))
        assert r.status_code == 200 and r.json()["map"]["image"] is not None
    assert drawn == [sid]
    step(c, sid, "viewer-a", 0.1, 7)
    assert live(c, sid, "viewer-a").content != bodies[0] and drawn == [sid, sid]


def test_the_map_image_is_sent_only_when_the_caller_lacks_it(c: TestClient) -> None:
    sid = create(c, "viewer-a")
    step(c, sid, "viewer-a", 0.0, 5)
    full = live(c, sid, "viewer-a").json()
    version = full["map"]["version"]
    assert re.fullmatch(r"[0-9a-f]{16}", version) and full["map"]["image"] is not None
    known = c.get(f"/v1/sessions/{sid}/live?map_version={version}", headers=auth("viewer-a"))
    assert known.json()["map"]["image"] is None and known.json()["map"]["version"] == version
    assert known.headers["etag"] != full["version"]  # the two answers differ, so do their tags
    stale = c.get(f"/v1/sessions/{sid}/live?map_version=00", headers=auth("viewer-a"))
    assert stale.json()["map"]["image"] is not None
    for bad in ("XYZ", "0" * 33, "%22%20"):
        r = c.get(f"/v1/sessions/{sid}/live?map_version={bad}", headers=auth("viewer-a"))
        assert r.status_code == 422, bad


def test_live_of_an_unknown_or_someone_elses_session_is_404(c: TestClient) -> None:
    sid = create(c, "viewer-a")
    for key, path in (("viewer-b", sid), ("viewer-a", "no-such-session")):
        r = live(c, path, key)
        assert r.status_code == 404 and r.json()["error"]["code"] == "SESSION_NOT_FOUND"
    assert live(c, sid, "viewer-a").json()["nodes"] == []  # before any call: an empty view
    assert c.get(f"/v1/sessions/{sid}/live").status_code == 401


def test_without_a_map_the_path_is_a_straight_line_and_said_so() -> None:
    state = SessionState(SessionConfig.create("chair", "vlv"))
    state.step((1.0, 2.0, 0.0), panorama_values=np.linspace(0, 1, DIRECTIONS))
    view = live_view(state, "s", "v")
    assert view["map"] is None and view["path_note"] == "no map: a straight line"
    assert view["path"] == [[1.0, 2.0], view["goals"][0]]


def test_an_unreachable_goal_gives_no_path_and_the_planners_reason() -> None:
    state = SessionState(SessionConfig.create("chair", "vlv", unknown="free"))
    state.step((0.0, 0.0, 0.0), panorama_values=np.linspace(0, 1, DIRECTIONS), grid=room_grid())
    cells = room_grid().data.copy()
    cells[:, 44:] = 100  # wall the room in two after the goals were drawn
    state.grid = OccupancyGrid(cells, 0.05, (-2.0, -2.0))
    state.last = Decision("goal", np.array([[1.5, 0.0]]), 0, 0, 1.0)
    view = live_view(state, "s", "v")
    assert view["path"] == [] and view["path_note"].startswith(("NO_VALID_PATH", "GOAL_OCC"))


def test_a_large_map_is_subsampled_to_the_image_limit() -> None:
    grid = OccupancyGrid(np.zeros((3000, 1200), np.int8), 0.05, (0.0, 0.0))
    image = map_image(grid, max_side_px=1024)
    assert (image["height_px"], image["width_px"]) == (1000, 400)
    assert image["pixel_m"] == pytest.approx(0.15)


# --- the pages ---------------------------------------------------------------------------------


def references(html: str) -> list[str]:
    return re.findall(r"""(?:src|href)\s*=\s*['"]([^'"]+)['"]""", html)


@pytest.mark.parametrize("path", ["/v1/sessions/any-id/view", "/v1/view"])
def test_the_pages_are_open_hold_no_data_and_load_only_from_this_server(
    c: TestClient, path: str
) -> None:
    page = c.get(path)  # no key
    assert page.status_code == 200 and "text/html" in page.headers["content-type"]
    csp = page.headers["content-security-policy"]
    assert "default-src 'none'" in csp and "connect-src 'self'" in csp
    assert page.headers["referrer-policy"] == "no-referrer"
    assert not re.search(r"https?://", page.text), "the page names another host"
    assert not re.search(r"<script(?![^>]*\bsrc=)", page.text), "an inline script"
    assert not re.search(r"\s(on\w+|style)\s*=", page.text), "an inline handler or style"
    for ref in references(page.text):
        if ref.startswith(("data:", "#")) or ref == "/v1/view":
            continue
        asset = c.get(ref)  # no key either
        assert asset.status_code == 200 and len(asset.content) > 100, ref
        assert not re.search(r"https?://", asset.text), ref
    if path != "/v1/view":
        sid = create(c, "viewer-a")
        assert c.get(f"/v1/sessions/{sid}/view").content == page.content  # the same shell


def test_only_the_pages_and_their_assets_are_open(c: TestClient) -> None:
    sid = create(c, "viewer-a")
    for path in (
        f"/v1/sessions/{sid}/live",
        f"/v1/sessions/{sid}",
        f"/v1/sessions/{sid}/view/x",
        "/v1/sessions",
        "/v1/viewx",
        "/v1/view/other",
    ):
        r = c.get(path)
        assert r.status_code == 401, path
