"""RedisSessionStore on a real Redis: what only a store shared between processes must get right.

Two store objects on one Redis and one prefix are two replicas' views (separate connection
pools); a child process that is SIGKILLed is a replica that dies holding a lock. The contract
shared with the in-memory store is in test_store_contract.py.
"""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import redis

from service.sessions import (
    SessionLimitReached,
    SessionNotFound,
    SessionStoreUnavailable,
)
from service.sessions.redis_store import RedisSessionStore
from sim_runner.launcher import free_port
from tests.service.sessions.stores import Stores

ROOT = Path(__file__).resolve().parents[3]


def sync_client(stores: Stores) -> redis.Redis:
    assert stores.redis_url is not None
    return redis.Redis.from_url(stores.redis_url, socket_timeout=5)


# -- data in Redis -----------------------------------------------------------------------------


def test_two_stores_share_sessions_and_all_keys_live_under_the_prefix(
    redis_stores: Stores,
) -> None:
    async def body() -> None:
        a, b = redis_stores.make(), redis_stores.make()
        sid = await a.create(b"v0", owner="k")
        assert await b.load(sid) == b"v0"
        await b.save(sid, b"v1")
        assert await a.load(sid) == b"v1"
        assert await a.info(sid) == await b.info(sid)
        assert (await a.count("k"), await b.count("k")) == (1, 1)
        async with a.lock(sid):
            keys = redis_stores.keys()
            assert keys and all(k.startswith(redis_stores.prefix.encode()) for k in keys)
        await a.close()
        # A store made later (a restarted replica) sees the same session.
        c = redis_stores.make()
        assert await c.load(sid) == b"v1"
        await c.delete(sid)
        # Nothing is left behind: no lock, no empty set, no hash.
        assert redis_stores.keys() == []

    redis_stores.run(body)


def test_info_times_come_from_the_redis_clock(redis_stores: Stores) -> None:
    async def body() -> None:
        store = redis_stores.make()
        with sync_client(redis_stores) as client:
            seconds, micros = client.time()
        redis_now = seconds + micros / 1e6
        sid = await store.create(b"s")
        first = await store.info(sid)
        assert abs(first.created - redis_now) < 5.0
        await asyncio.sleep(0.01)
        await store.load(sid)
        second = await store.info(sid)
        assert second.created == first.created
        assert second.last_used > first.last_used

    redis_stores.run(body)


def test_the_ttl_lives_in_redis(redis_stores: Stores) -> None:
    async def body() -> None:
        store = redis_stores.make(ttl_s=2.0)
        sid = await store.create(b"s", owner="o")
        key = f"{redis_stores.prefix}s:{sid}"
        with sync_client(redis_stores) as client:
            assert 0 < client.pttl(key) <= 2000
            await asyncio.sleep(1.0)  # a slower machine only lowers the TTL left further
            assert client.pttl(key) <= 1000
            await store.load(sid)
            assert client.pttl(key) > 1000  # refreshed by the load (a second of margin)
            # Redis forgets the session (polled), and the sets that counted it expire with it.
            deadline = time.monotonic() + 10
            while client.exists(key):
                assert time.monotonic() < deadline, "Redis never expired the session"
                await asyncio.sleep(0.02)
        with pytest.raises(SessionNotFound):
            await store.save(sid, b"late")
        assert redis_stores.keys() == []

    redis_stores.run(body)


def test_save_after_delete_from_another_replica_does_not_resurrect(redis_stores: Stores) -> None:
    async def body() -> None:
        a, b = redis_stores.make(), redis_stores.make()
        sid = await a.create(b"s")
        state = await a.load(sid)
        await b.delete(sid)
        with pytest.raises(SessionNotFound):
            await a.save(sid, state + b"!")
        with pytest.raises(SessionNotFound):
            await b.delete(sid)
        assert redis_stores.keys() == []

    redis_stores.run(body)


def test_lru_order_is_shared_between_replicas(redis_stores: Stores) -> None:
    async def body() -> None:
        a, b = redis_stores.make(max_sessions=3), redis_stores.make(max_sessions=3)
        s1 = await a.create(b"1", owner="o")
        s2 = await b.create(b"2", owner="o")
        s3 = await a.create(b"3")
        await b.load(s1)  # s2 is now the least recently used, whichever replica asks
        s4 = await a.create(b"4")
        with pytest.raises(SessionNotFound):
            await b.info(s2)
        assert [await b.load(s) for s in (s1, s3, s4)] == [b"1", b"3", b"4"]
        assert (await a.count(), await b.count("o")) == (3, 1)
        assert not sync_client(redis_stores).exists(f"{redis_stores.prefix}s:{s2}")

    redis_stores.run(body)


def test_max_owned_is_atomic_across_replicas(redis_stores: Stores) -> None:
    async def body() -> None:
        a, b = redis_stores.make(), redis_stores.make()

        async def attempt(store: RedisSessionStore) -> str | None:
            try:
                return await store.create(b"s", owner="key-1", max_owned=5)
            except SessionLimitReached as exc:
                assert (exc.owner, exc.limit) == ("key-1", 5)
                return None

        results = await asyncio.gather(*(attempt((a, b)[i % 2]) for i in range(20)))
        made = [r for r in results if r is not None]
        assert len(made) == 5
        assert (await a.count("key-1"), await b.count("key-1"), await a.count()) == (5, 5, 5)
        assert [await b.load(s) for s in made] == [b"s"] * 5

    redis_stores.run(body)


# -- locks across processes --------------------------------------------------------------------


def test_lock_excludes_across_replicas_and_loses_no_update(redis_stores: Stores) -> None:
    async def body() -> None:
        a, b = redis_stores.make(), redis_stores.make()
        sid = await a.create(b"0")
        inside = most_inside = 0

        async def worker(store: RedisSessionStore) -> None:
            nonlocal inside, most_inside
            async with store.lock(sid):
                inside += 1
                most_inside = max(most_inside, inside)
                value = int(await store.load(sid))
                await asyncio.sleep(0.005)
                await store.save(sid, str(value + 1).encode())
                inside -= 1

        await asyncio.gather(*(worker((a, b)[i % 2]) for i in range(20)))
        assert most_inside == 1
        assert await b.load(sid) == b"20"
        assert redis_stores.keys() == sorted(
            k.encode() for k in (f"{redis_stores.prefix}lru", f"{redis_stores.prefix}s:{sid}")
        )

    redis_stores.run(body)


def test_a_live_holder_keeps_its_lock_beyond_the_lease(redis_stores: Stores) -> None:
    async def body() -> None:
        a = redis_stores.make(lock_timeout_s=0.3)
        b = redis_stores.make(lock_timeout_s=0.3, lock_wait_s=3.0)
        sid = await a.create(b"0")
        holding = asyncio.Event()
        left_at = entered_at = 0.0

        async def holder() -> None:
            nonlocal left_at
            async with a.lock(sid):
                holding.set()
                await asyncio.sleep(1.0)  # over three leases: the lease is renewed meanwhile
                await a.save(sid, b"a")  # not fenced off: the lock is still a's
                left_at = time.monotonic()

        async def waiter() -> None:
            nonlocal entered_at
            await holding.wait()
            async with b.lock(sid):
                entered_at = time.monotonic()
                assert await b.load(sid) == b"a"

        await asyncio.gather(holder(), waiter())
        assert entered_at >= left_at > 0

    redis_stores.run(body)


def test_waiting_for_a_held_lock_is_bounded(redis_stores: Stores) -> None:
    async def body() -> None:
        a, b = redis_stores.make(), redis_stores.make(lock_wait_s=0.3)
        sid = await a.create(b"s")
        async with a.lock(sid):
            t0 = time.monotonic()
            with pytest.raises(SessionStoreUnavailable, match="locked"):
                async with b.lock(sid):
                    raise AssertionError("entered a held lock")
            assert 0.2 <= time.monotonic() - t0 < 2.0

    redis_stores.run(body)


def test_a_holder_whose_lease_lapsed_cannot_overwrite_the_next_holder(
    redis_stores: Stores,
) -> None:
    async def body() -> None:
        a, b = redis_stores.make(), redis_stores.make()
        sid = await a.create(b"0")
        lock_key = f"{redis_stores.prefix}lock:{sid}"
        async with a.lock(sid):
            state = await a.load(sid)
            sync_client(redis_stores).delete(lock_key)  # as if a's lease had run out

            async def save_as_b() -> None:
                async with b.lock(sid):
                    await b.save(sid, b"b")

            await asyncio.wait_for(save_as_b(), 2.0)
            with pytest.raises(SessionStoreUnavailable, match="lapsed"):
                await a.save(sid, state + b"a")
        assert await b.load(sid) == b"b"
        assert redis_stores.keys().count(lock_key.encode()) == 0

    redis_stores.run(body)


HOLDER = """
import asyncio, sys
from service.sessions.redis_store import RedisSessionStore

async def main() -> None:
    url, prefix, sid = sys.argv[1:4]
    store = RedisSessionStore.from_url(url, prefix=prefix, lock_timeout_s=0.5)
    async with store.lock(sid):
        await asyncio.sleep(60)

asyncio.run(main())
"""


def test_a_sigkilled_holder_frees_the_lock_after_its_lease(redis_stores: Stores) -> None:
    assert redis_stores.redis_url is not None
    lock_key = f"{redis_stores.prefix}lock:the-session"
    child = subprocess.Popen(
        [sys.executable, "-c", HOLDER, redis_stores.redis_url, redis_stores.prefix, "the-session"],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    try:
        with sync_client(redis_stores) as client:
            deadline = time.monotonic() + 20.0
            while not client.exists(lock_key):
                assert child.poll() is None, "the lock holder exited"
                assert time.monotonic() < deadline, "the child never took the lock"
                time.sleep(0.02)

        async def body() -> None:
            store = redis_stores.make(lock_timeout_s=0.5, lock_wait_s=1.0)
            # Alive, the child renews its 0.5 s lease: a 1 s wait gets nowhere.
            with pytest.raises(SessionStoreUnavailable):
                async with store.lock("the-session"):
                    raise AssertionError("entered a lock a live process holds")
            child.send_signal(signal.SIGKILL)
            t0 = time.monotonic()
            async with store.lock("the-session"):
                waited = time.monotonic() - t0
            assert waited < 1.0 + 0.5  # within the (1 s) wait: the lease freed it

        redis_stores.run(body)
    finally:
        child.kill()
        child.wait(timeout=10)


# -- Redis unreachable -------------------------------------------------------------------------


def test_an_unreachable_redis_raises_session_store_unavailable() -> None:
    async def body() -> None:
        url = f"redis://127.0.0.1:{free_port()}/0"  # nobody listens there
        store = RedisSessionStore.from_url(url, socket_timeout_s=0.5, connect_timeout_s=0.5)
        try:
            calls = [
                lambda: store.create(b"s"),
                lambda: store.load("x"),
                lambda: store.save("x", b"s"),
                lambda: store.delete("x"),
                lambda: store.info("x"),
                lambda: store.count(),
                lambda: store.count("o"),
                lambda: store.ping(),
            ]
            for call in calls:
                t0 = time.monotonic()
                with pytest.raises(SessionStoreUnavailable, match=r"127\.0\.0\.1"):
                    await call()
                assert time.monotonic() - t0 < 3.0
            with pytest.raises(SessionStoreUnavailable):
                async with store.lock("x"):
                    raise AssertionError("locked without a Redis")
        finally:
            await store.close()

    asyncio.run(asyncio.wait_for(body(), 30.0))


def test_the_api_answers_503_envelopes_when_redis_is_unreachable() -> None:
    from fastapi.testclient import TestClient

    from service.app import create_app
    from service.config import Settings

    settings = Settings(
        session_store=f"redis://127.0.0.1:{free_port()}/0", untrained=True, torch_threads=1
    )
    with TestClient(create_app(settings), raise_server_exceptions=False) as client:
        created = client.post("/v1/sessions", json={"category": "chair"})
        assert created.status_code == 503
        assert created.json()["error"]["code"] == "SESSION_STORE_UNAVAILABLE"
        assert created.headers["Retry-After"] == "1"
        assert "127.0.0.1" not in created.text  # where the Redis is stays in the log
        got = client.get("/v1/sessions/some-id")
        assert (got.status_code, got.json()["error"]["code"]) == (503, "SESSION_STORE_UNAVAILABLE")
        deadline = time.monotonic() + 60.0
        while True:  # the model loads in the background; then the store is what is not ready
            ready = client.get("/readyz")
            assert ready.status_code == 503
            if "session store" in ready.json()["error"]["message"]:
                break
            assert time.monotonic() < deadline, ready.text
            time.sleep(0.1)
        assert ready.json()["error"]["code"] == "NOT_READY"


def test_from_url_validates_its_arguments(redis_url: str) -> None:
    bad = [
        {"ttl_s": 0},
        {"ttl_s": float("nan")},
        {"max_sessions": 0},
        {"prefix": ""},
        {"lock_timeout_s": 0},
        {"lock_wait_s": -1},
    ]
    for kwargs in bad:
        (name,) = kwargs
        with pytest.raises(ValueError, match=f"^{name} must"):
            RedisSessionStore.from_url(redis_url, **kwargs)


def test_readyz_answers_within_2_s_while_redis_hangs_and_recovers_after() -> None:
    """A Redis that accepts nothing (SIGSTOP: connections open, no reply) makes the store's
    client wait its socket timeout, three times with retries; /readyz must not."""
    import shutil

    from fastapi.testclient import TestClient

    from service.app import create_app
    from service.config import Settings

    binary = shutil.which("redis-server")
    if binary is None:
        pytest.skip("no redis-server binary to stop and continue")
    port = free_port()
    server = subprocess.Popen(
        [binary, "--bind", "127.0.0.1", "--port", str(port), "--save", "", "--appendonly", "no"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        settings = Settings(session_store=f"redis://127.0.0.1:{port}/0", untrained=True)
        with TestClient(create_app(settings), raise_server_exceptions=False) as client:
            deadline = time.monotonic() + 60.0
            while client.get("/readyz").status_code != 200:  # model and Redis both up
                assert time.monotonic() < deadline, client.get("/readyz").text
                time.sleep(0.1)
            server.send_signal(signal.SIGSTOP)
            for _ in range(3):
                t0 = time.monotonic()
                r = client.get("/readyz")
                took = time.monotonic() - t0
                assert took < 2.0, f"/readyz took {took:.2f} s while Redis hung"
                assert r.status_code == 503
                assert r.json()["error"]["message"] == "session store unavailable"
                assert str(port) not in r.text
            server.send_signal(signal.SIGCONT)
            deadline = time.monotonic() + 20.0  # a connection cancelled mid-call is dropped
            while (r := client.get("/readyz")).status_code != 200:
                assert time.monotonic() < deadline, r.text
                time.sleep(0.1)
    finally:
        server.send_signal(signal.SIGCONT)
        server.kill()
        server.wait(timeout=10)
