"""A rolling upgrade that changes the session state's format, on one Redis.

Today's server (old, reads and writes ``vlv-session/1``) and a newer one (``newer_replica``:
writes ``vlv-session/2``, reads both) share a real Redis and one key prefix, as replicas do
while an upgrade rolls. The newer one serves the old one's sessions; once it has written one,
the old one refuses it with 409 SESSION_FORMAT_UNSUPPORTED on every route (and never
overwrites it), leaves it out of the list, and can still delete it. No answer is a 5xx.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
import redis

from sim_runner.launcher import ServerProcess, spawn_server

KEY = "rolling-upgrade-key"
H = {"Authorization": f"Bearer {KEY}"}
BODY = {"pose": {"x": 0, "y": 0, "heading_rad": 0}, "panorama": {"values": [0.5] * 12}}


@pytest.fixture(scope="module")
def replicas(
    tmp_path_factory: pytest.TempPathFactory, redis_url: str, server_env: dict[str, str]
) -> Iterator[dict[str, ServerProcess]]:
    prefix = f"test-upgrade-{uuid.uuid4().hex}:"
    env = {
        **server_env,
        "VLV_TORCH_THREADS": "1",
        "VLV_API_KEYS": KEY,
        "VLV_SESSION_STORE": redis_url,
        "VLV_SESSION_KEY_PREFIX": prefix,
    }
    log_dir = tmp_path_factory.mktemp("upgrade")
    modules = {"old": "service", "new": "tests.e2e.newer_replica"}
    with ThreadPoolExecutor(2) as pool:
        futures = {
            name: pool.submit(spawn_server, log_dir, env, module=module)
            for name, module in modules.items()
        }
        started = {name: f.result(timeout=180) for name, f in futures.items()}
    try:
        yield started
    finally:
        for server in started.values():
            server.stop()
        with redis.Redis.from_url(redis_url, socket_timeout=5) as r:
            keys = list(r.scan_iter(match=f"{prefix}*", count=1000))
            if keys:
                r.delete(*keys)


def answers(c: httpx.Client, sid: str) -> dict[str, tuple[int, str | None, object]]:
    calls = {
        "GET": c.get(f"/v1/sessions/{sid}"),
        "next_goal": c.post(f"/v1/sessions/{sid}/next_goal", json=BODY),
        "map.png": c.get(f"/v1/sessions/{sid}/map.png"),
        "live": c.get(f"/v1/sessions/{sid}/live"),
    }
    out = {}
    for name, r in calls.items():
        error = r.json()["error"] if r.status_code >= 400 else {}
        out[name] = (r.status_code, error.get("code"), (error.get("details") or {}).get("format"))
    return out


def listed(c: httpx.Client) -> list[str]:
    r = c.get("/v1/sessions")
    assert r.status_code == 200, r.text
    return [s["session_id"] for s in r.json()["sessions"]]


def test_old_and_new_replicas_share_one_redis_through_a_format_change(
    replicas: dict[str, ServerProcess],
) -> None:
    with (
        httpx.Client(base_url=replicas["old"].url, headers=H, timeout=30) as old,
        httpx.Client(base_url=replicas["new"].url, headers=H, timeout=30) as new,
    ):
        made = [old.post("/v1/sessions", json={"category": "bed"}) for _ in range(2)]
        upgraded, untouched = (r.json()["session_id"] for r in made)
        # The newer replica reads what the old one wrote, and writes its own format.
        assert set(answers(new, upgraded).values()) == {(200, None, None)}
        refused = answers(old, upgraded)
        assert refused == dict.fromkeys(
            refused, (409, "SESSION_FORMAT_UNSUPPORTED", "vlv-session/2")
        ), refused
        # The refusals wrote nothing: the newer replica still has its state, calls counted.
        assert new.get(f"/v1/sessions/{upgraded}").json()["calls"] == 1
        assert listed(old) == [untouched]  # left out where it cannot be read...
        assert set(listed(new)) == {upgraded, untouched}  # ...but not where it can
        assert set(answers(old, untouched).values()) == {(200, None, None)}
        assert old.delete(f"/v1/sessions/{upgraded}").status_code == 204
        assert new.get(f"/v1/sessions/{upgraded}").status_code == 404
        assert new.delete(f"/v1/sessions/{untouched}").status_code == 204
    log = replicas["old"].log()
    assert "Traceback" not in log and "listing skipped session" in log
