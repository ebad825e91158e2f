"""Sessions over a real server: a scripted route against the pure module, and concurrency (the
bad calls run in-process: tests/service/test_bad_session_calls.py)."""

from __future__ import annotations

import asyncio
import math
from typing import Any

import httpx
import numpy as np
import pytest

from client import ApiError, AsyncClient, Client, Detection
from service.policy import Detection as PolicyDetection
from service.policy import SessionConfig, SessionState
from sim_runner.launcher import spawn_server
from tests.service.test_bad_session_calls import house, panorama_values


def script(seed: int = 0) -> list[dict[str, Any]]:
    """A route: scans at reasoning locations, an infeasible goal, a last scan that stops."""
    g = house()
    rng = np.random.default_rng(seed)
    dx = float(rng.uniform(-0.3, 0.3))
    stop_det: list[list[dict]] = [[] for _ in range(12)]
    stop_det[4] = [{"category": "toilet", "score": 0.9, "distance_m": 0.8}]
    seen: list[list[dict]] = [[] for _ in range(12)]
    seen[2] = [{"category": "toilet", "score": 0.6, "distance_m": 3.0}]
    return [
        {"pose": (0.0 + dx, 0.0, 0.0), "values": panorama_values(seed), "grid": g},
        {
            "pose": (1.2 + dx, 0.4, 0.3),
            "values": panorama_values(seed + 1),
            "detections": seen,
            "feedback": "reached",
        },
        {"pose": (1.5 + dx, 0.8, 0.6), "feedback": "infeasible", "grid": g},
        {"pose": (3.0 + dx, 1.5, 1.0), "values": panorama_values(seed + 2), "feedback": "timeout"},
        {
            "pose": (5.0 + dx, 1.6, 0.0),
            "values": panorama_values(seed + 3),
            "feedback": "reached",
            "detections": stop_det,
        },
    ]


def run_local(category: str, steps: list[dict[str, Any]], **options: Any) -> list[tuple]:
    """The pure module on the same inputs."""
    state = SessionState(SessionConfig.create(category, **options))
    out = []
    for s in steps:
        det = None
        if "detections" in s:
            det = [[PolicyDetection(**d) for d in image] for image in s["detections"]]
        values = None if "values" not in s else np.asarray(s["values"])
        d = state.step(
            s["pose"],
            panorama_values=values,
            detections=det,
            grid=s.get("grid"),
            feedback=s.get("feedback"),
        )
        out.append((d.action, d.node, d.direction, d.goals_xy))
    return out


def drive(c: Client, sid: str, steps: list[dict[str, Any]]) -> list[tuple]:
    out = []
    for s in steps:
        r = c.next_goal(
            sid,
            s["pose"],
            values=s.get("values"),
            detections=s.get("detections"),
            grid=s.get("grid"),
            feedback=s.get("feedback"),
        )
        out.append((r.action, r.node, r.direction, r.goals_xy))
    return out


def assert_same(a: list[tuple], b: list[tuple]) -> None:
    assert len(a) == len(b)
    for (aa, an, ad, ag), (ba, bn, bd, bg) in zip(a, b, strict=True):
        assert (aa, an, ad) == (ba, bn, bd)
        np.testing.assert_allclose(ag, bg, rtol=0, atol=1e-9)


@pytest.fixture(scope="module")
def c(base_url: str) -> Client:
    with Client(base_url) as client:
        yield client


def test_scripted_route_matches_the_pure_module(c: Client) -> None:
    steps = script()
    sid = c.create_session("toilet", seed=3)
    served = drive(c, sid, steps)
    local = run_local("toilet", steps, seed=3)
    assert_same(served, local)
    assert [a for a, *_ in served] == ["goal", "goal", "goal", "goal", "stop"]
    view = c.session(sid)
    assert view["status"] == "stopped"
    assert len(view["nodes"]) == 4 and view["edges"]
    assert view["heap_size"] == 12 * 4 - view["pops"] - 0
    assert view["nodes"][1]["detections"][2] == pytest.approx(0.6)
    # Stopped is final.
    with pytest.raises(ApiError) as err:
        c.next_goal(sid, (5.0, 1.6, 0.0), values=panorama_values(9))
    assert (err.value.status, err.value.code) == (409, "SESSION_STOPPED")


def test_goals_lie_in_the_popped_wedge_and_off_obstacles(c: Client) -> None:
    g = house()
    sid = c.create_session("bed", method="topological_exploration")
    r = c.next_goal(sid, (0.0, 0.0, 0.4), values=[0.0] * 12, grid=g)
    assert r.action == "goal" and len(r.goals_xy) > 0
    heading = 0.4 + r.direction * math.pi / 6
    rel = r.goals_xy - [0.0, 0.0]
    dist = np.linalg.norm(rel, axis=1)
    off = np.angle(np.exp(1j * (np.arctan2(rel[:, 1], rel[:, 0]) - heading)))
    assert ((dist >= 1.0 - 1e-9) & (dist <= 2.0 + 1e-9)).all()
    assert (np.abs(off) <= math.radians(7) + 1e-9).all()
    for x, y in r.goals_xy:
        assert g.data[g.world_to_cell(x, y)] < 65


def test_panorama_images_are_scored_by_the_model(c: Client) -> None:
    rng = np.random.default_rng(5)
    images = [rng.integers(0, 256, (64, 64, 3), dtype=np.uint8) for _ in range(12)]
    values = c.value(images).for_class("couch")
    sid = c.create_session("couch", seed=1)
    r = c.next_goal(sid, (0.0, 0.0, 0.0), images=images, grid=house())
    node = c.session(sid)["nodes"][0]
    np.testing.assert_allclose(node["values"], values, atol=1e-4)
    local = run_local(
        "couch", [{"pose": (0.0, 0.0, 0.0), "values": values, "grid": house()}], seed=1
    )
    assert (r.action, r.node, r.direction) == local[0][:3]
    assert set(r.timings_ms) == {"decode", "model", "policy"} and r.timings_ms["model"] > 0


def test_values_panorama_does_not_need_images(c: Client) -> None:
    sid = c.create_session("chair", method="vlv", lambdas=[1.0, 0.0, 0.0])
    values = [0.1] * 12
    values[7] = 0.8
    assert c.next_goal(sid, (0.0, 0.0, 0.0), values=values).direction == 7


def test_delete_then_404(c: Client) -> None:
    sid = c.create_session("bed")
    c.next_goal(sid, (0.0, 0.0, 0.0), values=[0.0] * 12)
    c.delete_session(sid)
    for call in (
        lambda: c.next_goal(sid, (0.0, 0.0, 0.0), values=[0.0] * 12),
        lambda: c.session(sid),
        lambda: c.delete_session(sid),
        lambda: c.session_map_png(sid),
    ):
        with pytest.raises(ApiError) as err:
            call()
        assert (err.value.status, err.value.code) == (404, "SESSION_NOT_FOUND")


def test_session_ids_are_unguessable(c: Client) -> None:
    ids = {c.create_session("bed") for _ in range(20)}
    assert len(ids) == 20 and all(len(i) >= 22 for i in ids)


def test_detection_from_mask_helper_feeds_policy_stop(c: Client) -> None:
    from client import detection_from_mask

    depth = np.full((48, 64), 3.0, np.float32)
    mask = np.zeros((48, 64), bool)
    mask[10:30, 20:40] = True
    depth[mask] = 0.7
    depth[12, 22] = np.nan  # a hole does not move the median
    det = detection_from_mask("toilet", 0.92, mask, depth)
    assert det.distance_m == pytest.approx(0.7)
    detections: list[list[Detection]] = [[] for _ in range(12)]
    detections[0] = [det]
    sid = c.create_session("toilet", stop_distance_m=1.0)
    r = c.next_goal(sid, (0.0, 0.0, 0.0), values=[0.0] * 12, detections=detections)
    assert r.action == "stop" and r.direction == 0


# --- concurrency ---------------------------------------------------------------------------


def test_50_sessions_in_parallel_match_each_run_alone(base_url: str) -> None:
    scripts = [script(seed) for seed in range(50)]
    categories = ["bed", "chair", "couch", "dining_table", "toilet"]

    async def one(c: AsyncClient, k: int) -> list[tuple]:
        sid = await c.create_session(categories[k % 5], seed=k)
        out = []
        for s in scripts[k]:
            r = await c.next_goal(
                sid,
                s["pose"],
                values=s.get("values"),
                detections=s.get("detections"),
                grid=s.get("grid"),
                feedback=s.get("feedback"),
            )
            out.append((r.action, r.node, r.direction, r.goals_xy))
        await c.delete_session(sid)
        return out

    async def main() -> list[list[tuple]]:
        async with AsyncClient(base_url, timeout=120) as c:
            return await asyncio.gather(*(one(c, k) for k in range(50)))

    parallel = asyncio.run(main())
    with Client(base_url) as c:
        for k in range(50):
            sid = c.create_session(categories[k % 5], seed=k)
            assert_same(parallel[k], drive(c, sid, scripts[k]))
            c.delete_session(sid)


def test_one_session_hammered_concurrently_stays_consistent(base_url: str) -> None:
    """Concurrent calls on one session are serialised: every pop is distinct, none is lost."""

    async def main() -> tuple[list, dict]:
        async with AsyncClient(base_url) as c:
            sid = await c.create_session("bed", k=10, backtrack_rejection=False)
            await c.next_goal(sid, (0.0, 0.0, 0.0), values=panorama_values(0))
            rs = await asyncio.gather(
                *(c.next_goal(sid, (0.0, 0.0, 0.0), feedback="infeasible") for _ in range(8))
            )
            return rs, await c.session(sid)

    rs, view = asyncio.run(main())
    popped = [(r.node, r.direction) for r in rs]
    assert len(set(popped)) == 8
    assert view["calls"] == 9 and view["pops"] == 9 and view["heap_size"] == 3


def test_eviction_and_ttl_over_http(tmp_path) -> None:
    import time

    ttl_s = 3.0  # the eviction checks run within it with seconds to spare
    env = {"VLV_MAX_SESSIONS": "3", "VLV_SESSION_TTL_S": str(ttl_s), "VLV_LOG_LEVEL": "warning"}
    env["VLV_LIST_SESSIONS_WITHOUT_KEYS"] = "true"  # the test polls the listing, keys are off
    with spawn_server(tmp_path, env) as server, Client(server.url) as c:
        ids = [c.create_session("bed") for _ in range(4)]
        with pytest.raises(ApiError) as err:
            c.session(ids[0])  # the least recently used went when the 4th came
        assert err.value.code == "SESSION_NOT_FOUND"
        used = time.monotonic()
        c.session(ids[3])  # a use: its idle TTL starts again here
        # Polled through the listing, which does not count as use, until it is gone.
        deadline = used + ttl_s + 15
        while ids[3] in {s["session_id"] for s in c.sessions()}:
            assert time.monotonic() < deadline, "the session outlived its TTL"
            time.sleep(0.05)
        assert time.monotonic() - used >= ttl_s  # not before the TTL after its last use
        with pytest.raises(ApiError) as err:
            c.session(ids[3])  # idle past the TTL
        assert err.value.code == "SESSION_NOT_FOUND"


def test_map_png_pictures_the_session(c: Client, base_url: str) -> None:
    import cv2

    sid = c.create_session("toilet", seed=3)
    drive(c, sid, script()[:4])
    img = cv2.imdecode(np.frombuffer(c.session_map_png(sid), np.uint8), cv2.IMREAD_COLOR)
    assert img is not None and max(img.shape[:2]) >= 800 - 1
    # The map's free space is light and its walls dark; the drawing adds colour (rays, goals).
    grey = img.mean(axis=2)
    assert (grey > 200).mean() > 0.2 and (grey < 60).any()
    assert (np.ptp(img.astype(int), axis=2) > 60).any()
    r = httpx.get(f"{base_url}/v1/sessions/{sid}/map.png", params={"max_side_px": 200})
    assert r.headers["content-type"] == "image/png"
    small = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
    assert max(small.shape[:2]) < 400
    bad = httpx.get(f"{base_url}/v1/sessions/{sid}/map.png", params={"max_side_px": 10})
    assert bad.status_code == 422
