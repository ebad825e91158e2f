"""A session store that holds a bad entry: the server answers for it, lists around it, deletes it.

Bad entries are forged directly in a real Redis (what a partial write, a bug or a replica of
another version could leave), or handed to the in-memory store as bytes that are no state. For
each, on a real app: the owner's list still answers 200 without it (and logs it), every
per-session route answers 409 with the envelope and a code of its own, never a 5xx, another
key still gets 404, and DELETE removes the entry from Redis, sets included.
"""

from __future__ import annotations

import io
import json
import logging
import uuid
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
import redis
from fastapi.testclient import TestClient

from service.app import create_app
from service.config import Settings
from service.policy import SessionConfig, SessionState
from service.security import principal_id

KEY, OTHER = "corrupt-test-key-a", "corrupt-test-key-b"
BODY = {"pose": {"x": 0, "y": 0, "heading_rad": 0}, "panorama": {"values": [0.5] * 12}}


def auth(key: str | None) -> dict[str, str]:
    return {} if key is None else {"Authorization": f"Bearer {key}"}


def restamped(state: bytes, fmt: str) -> bytes:
    """A valid state whose record names another format version (what a newer replica writes)."""
    with np.load(io.BytesIO(state), allow_pickle=False) as z:
        arrays = {name: z[name] for name in z.files}
    meta = json.loads(arrays["meta"].tobytes())
    arrays["meta"] = np.frombuffer(json.dumps({**meta, "format": fmt}).encode(), np.uint8)
    out = io.BytesIO()
    np.savez(out, **arrays)
    return out.getvalue()


GOOD_STATE = SessionState(SessionConfig.create("bed")).to_bytes()

#: Forgeries of a session's hash: each takes the Redis client and the session's key.
FORGERIES: dict[str, Callable[[redis.Redis, str], Any]] = {
    "state-garbage": lambda r, k: r.hset(k, "state", b"\x00not a state"),
    "state-truncated": lambda r, k: r.hset(k, "state", GOOD_STATE[: len(GOOD_STATE) // 2]),
    "state-missing": lambda r, k: r.hdel(k, "state"),
    "created-malformed": lambda r, k: r.hset(k, "created", "yesterday"),
    "created-huge": lambda r, k: r.hset(k, "created", "9" * 5000),
    "last-used-missing": lambda r, k: r.hdel(k, "last_used"),
    "owner-not-utf8": lambda r, k: r.hset(k, "owner", b"\xff\xfe\x00"),
    "not-a-hash": lambda r, k: (r.delete(k), r.set(k, "a string")),
    "a-list": lambda r, k: (r.delete(k), r.rpush(k, "x", "y")),
}
#: The forgeries after which the entry names no owner that reads.
UNOWNED = ("owner-not-utf8", "not-a-hash", "a-list")
CODES = {"format-v99": "SESSION_FORMAT_UNSUPPORTED"}
FORGERIES["format-v99"] = lambda r, k: r.hset(k, "state", restamped(GOOD_STATE, "vlv-session/99"))


@pytest.fixture
def prefix(redis_url: str) -> Iterator[str]:
    prefix = f"test-corrupt-{uuid.uuid4().hex}:"
    yield prefix
    with redis.Redis.from_url(redis_url, socket_timeout=5) as r:
        keys = list(r.scan_iter(match=f"{prefix}*", count=1000))
        if keys:
            r.delete(*keys)


def app_client(**settings: Any) -> TestClient:
    app = create_app(Settings(untrained=True, untrained_input_size=32, torch_threads=1, **settings))
    return TestClient(app, raise_server_exceptions=False)


def per_session_answers(c: TestClient, sid: str, key: str | None) -> dict[str, Any]:
    """Status and code of every route on one session (DELETE aside)."""
    h = auth(key)
    calls = {
        "GET": c.get(f"/v1/sessions/{sid}", headers=h),
        "next_goal": c.post(f"/v1/sessions/{sid}/next_goal", json=BODY, headers=h),
        "map.png": c.get(f"/v1/sessions/{sid}/map.png", headers=h),
        "live": c.get(f"/v1/sessions/{sid}/live", headers=h),
    }
    out = {}
    for name, r in calls.items():
        body = r.json() if r.headers.get("content-type", "").startswith("application/json") else {}
        out[name] = (r.status_code, body.get("error", {}).get("code"))
    return out


@pytest.mark.parametrize("forgery", sorted(FORGERIES))
def test_a_forged_redis_entry_is_answered_listed_around_and_deleted(
    redis_url: str, prefix: str, forgery: str, caplog: pytest.LogCaptureFixture
) -> None:
    with app_client(
        session_store=redis_url, session_key_prefix=prefix, api_keys=f"{KEY},{OTHER}"
    ) as c:
        good, bad = (
            c.post("/v1/sessions", json={"category": "bed"}, headers=auth(KEY)).json()["session_id"]
            for _ in range(2)
        )
        skey = f"{prefix}s:{bad}"
        with redis.Redis.from_url(redis_url, socket_timeout=5) as r:
            FORGERIES[forgery](r, skey)
        with caplog.at_level(logging.WARNING):
            listed = c.get("/v1/sessions", headers=auth(KEY))
        assert listed.status_code == 200, listed.text
        assert [s["session_id"] for s in listed.json()["sessions"]] == [good]
        assert "listing skipped session" in caplog.text and bad not in caplog.text
        code = CODES.get(forgery, "SESSION_CORRUPT")
        answers = per_session_answers(c, bad, KEY)
        assert answers == dict.fromkeys(answers, (409, code)), answers
        # Another key: 404 as for any session not its own, unless the owner itself is unreadable.
        theirs = per_session_answers(c, bad, OTHER)
        if forgery not in UNOWNED:
            assert set(theirs.values()) == {(404, "SESSION_NOT_FOUND")}, theirs
        assert all(status < 500 for status, _ in theirs.values()), theirs
        assert c.delete(f"/v1/sessions/{bad}", headers=auth(KEY)).status_code == 204
        assert c.get(f"/v1/sessions/{bad}", headers=auth(KEY)).status_code == 404
        with redis.Redis.from_url(redis_url, socket_timeout=5) as r:
            assert not r.exists(skey)
            assert r.zscore(f"{prefix}lru", bad) is None
            # An entry that no longer names its owner leaves its owner's count member, which
            # ages out with the idle TTL like any expired session's.
            if forgery not in UNOWNED:
                assert r.zscore(f"{prefix}o:{principal_id(KEY)}", bad) is None
        assert per_session_answers(c, good, KEY)["GET"] == (200, None)


def test_an_entry_of_another_key_stays_that_keys_to_delete(redis_url: str, prefix: str) -> None:
    with app_client(
        session_store=redis_url, session_key_prefix=prefix, api_keys=f"{KEY},{OTHER}"
    ) as c:
        sid = c.post("/v1/sessions", json={"category": "bed"}, headers=auth(KEY)).json()[
            "session_id"
        ]
        with redis.Redis.from_url(redis_url, socket_timeout=5) as r:
            r.hset(f"{prefix}s:{sid}", "created", "not a time")
        assert c.delete(f"/v1/sessions/{sid}", headers=auth(OTHER)).status_code == 404
        assert c.get(f"/v1/sessions/{sid}", headers=auth(KEY)).status_code == 409
        assert c.delete(f"/v1/sessions/{sid}", headers=auth(KEY)).status_code == 204


def test_without_keys_one_bad_entry_does_not_break_everyones_list(
    redis_url: str, prefix: str
) -> None:
    settings = {"session_store": redis_url, "session_key_prefix": prefix}
    with app_client(**settings, list_sessions_without_keys=True) as c:
        sids = [
            c.post("/v1/sessions", json={"category": "chair"}).json()["session_id"] for _ in "ab"
        ]
        with redis.Redis.from_url(redis_url, socket_timeout=5) as r:
            r.hset(f"{prefix}s:{sids[0]}", "state", b"PK\x03\x04 a zip that is not")
            r.hset(f"{prefix}s:{sids[1]}", "last_used", "-")
            r.zadd(f"{prefix}lru", {"no-such-hash": 1e18})  # a member whose hash is gone
        listed = c.get("/v1/sessions")
        assert listed.status_code == 200 and listed.json()["sessions"] == [], listed.text
        for sid in sids:
            assert set(per_session_answers(c, sid, None).values()) == {(409, "SESSION_CORRUPT")}
            assert c.delete(f"/v1/sessions/{sid}").status_code == 204
        # A full store evicts around a bad entry too (the eviction reads the victim's owner).
    with app_client(**settings, max_sessions=1) as c, redis.Redis.from_url(redis_url) as r:
        sid = c.post("/v1/sessions", json={"category": "chair"}).json()["session_id"]
        r.delete(f"{prefix}s:{sid}")
        r.set(f"{prefix}s:{sid}", "a string")
        made = c.post("/v1/sessions", json={"category": "chair"})
        assert made.status_code == 201, made.text
        assert not r.exists(f"{prefix}s:{sid}")


def test_the_in_memory_store_answers_the_same_for_a_state_that_does_not_read() -> None:
    with app_client(list_sessions_without_keys=True) as c:
        good = c.post("/v1/sessions", json={"category": "bed"}).json()["session_id"]
        store = c.app.state.vlv.sessions
        bad = c.portal.call(store.create, b"not a state")
        newer = c.portal.call(store.create, restamped(GOOD_STATE, "vlv-session/2"))
        listed = c.get("/v1/sessions").json()
        assert [s["session_id"] for s in listed["sessions"]] == [good]
        assert listed["count"] == 3  # the count is of entries, read or not
        for sid, code in ((bad, "SESSION_CORRUPT"), (newer, "SESSION_FORMAT_UNSUPPORTED")):
            answers = per_session_answers(c, sid, None)
            assert answers == dict.fromkeys(answers, (409, code)), answers
            assert c.delete(f"/v1/sessions/{sid}").status_code == 204
        detail = per_session_answers(c, good, None)
        assert detail["GET"] == (200, None)
