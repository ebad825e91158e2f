"""InMemorySessionStore's own behaviour, on a fake clock: exact TTL edges, sweeps, FIFO locks.

What every store must do (round trips, ids, copies, LRU, caps, locks) is in
test_store_contract.py, which runs on this store and on Redis alike.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable
from typing import Any

import pytest

from service.sessions import (
    InMemorySessionStore,
    SessionNotFound,
    SessionStore,
)

TTL = 60.0


class FakeClock:
    """A clock the test moves by hand, so TTL tests need no sleeps."""

    def __init__(self, now: float = 1000.0) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds


def make_store(
    clock: FakeClock | None = None, wall: FakeClock | None = None, **kwargs: Any
) -> InMemorySessionStore:
    kwargs.setdefault("ttl_s", TTL)
    return InMemorySessionStore(
        clock=clock or FakeClock(), wall_clock=wall or FakeClock(1.7e9), **kwargs
    )


def run(coro_fn: Callable[[], Awaitable[None]]) -> None:
    """Run one async test body on a fresh event loop (pytest-asyncio is not installed)."""

    async def main() -> None:
        await coro_fn()

    asyncio.run(main())


# -- basics ------------------------------------------------------------------------------------


def test_session_not_found_carries_the_id() -> None:
    async def body() -> None:
        store = make_store()
        with pytest.raises(SessionNotFound) as exc:
            await store.load("no-such-id")
        assert exc.value.session_id == "no-such-id"
        assert isinstance(exc.value, KeyError)
        assert "no-such-id" in str(exc.value)

    run(body)


def test_is_a_session_store_and_validates_arguments() -> None:
    assert isinstance(make_store(), SessionStore)
    with pytest.raises(TypeError, match="abstract"):
        SessionStore()  # type: ignore[abstract]
    for kwargs in ({"ttl_s": 0}, {"ttl_s": -1}, {"ttl_s": float("nan")}, {"max_sessions": 0}):
        (name,) = kwargs
        with pytest.raises(ValueError, match=f"^{name} must be"):
            InMemorySessionStore(**kwargs)


# -- idle TTL ----------------------------------------------------------------------------------


@pytest.mark.parametrize("op", ["load", "save", "delete", "info"])
def test_idle_session_expires_on_every_access(op: str) -> None:
    async def body() -> None:
        clock = FakeClock()
        store = make_store(clock)
        sid = await store.create(b"s")
        clock.advance(TTL - 0.001)
        await store.info(sid)  # still alive just before the TTL
        clock.advance(0.001)
        call = {
            "load": lambda: store.load(sid),
            "save": lambda: store.save(sid, b"new"),
            "delete": lambda: store.delete(sid),
            "info": lambda: store.info(sid),
        }[op]
        with pytest.raises(SessionNotFound) as exc:
            await call()
        assert exc.value.session_id == sid
        # Gone for good: turning the clock back does not resurrect it.
        clock.advance(-TTL)
        with pytest.raises(SessionNotFound):
            await store.load(sid)

    run(body)


@pytest.mark.parametrize("op", ["load", "save"])
def test_load_and_save_refresh_the_ttl(op: str) -> None:
    async def body() -> None:
        clock = FakeClock()
        store = make_store(clock)
        sid = await store.create(b"s")
        for _ in range(5):  # 5 * 0.9 TTL > TTL in total, but never TTL idle
            clock.advance(0.9 * TTL)
            if op == "load":
                await store.load(sid)
            else:
                await store.save(sid, b"s")
        clock.advance(0.9 * TTL)
        assert await store.load(sid) == b"s"
        clock.advance(TTL)
        with pytest.raises(SessionNotFound):
            await store.load(sid)

    run(body)


def test_info_does_not_refresh_the_ttl_and_reports_wall_times() -> None:
    async def body() -> None:
        clock, wall = FakeClock(), FakeClock(1.7e9)
        store = make_store(clock, wall)
        sid = await store.create(b"s")
        info = await store.info(sid)
        assert info.created == info.last_used == 1.7e9

        clock.advance(0.5 * TTL)
        wall.advance(30.0)
        await store.load(sid)
        info = await store.info(sid)
        assert (info.created, info.last_used) == (1.7e9, 1.7e9 + 30.0)

        clock.advance(0.6 * TTL)
        wall.advance(40.0)
        await store.info(sid)  # must not count as use ...
        clock.advance(0.6 * TTL)
        with pytest.raises(SessionNotFound):  # ... so 1.2 TTL after the load it is gone
            await store.info(sid)

    run(body)


def test_count_excludes_expired_and_sweep_frees_memory() -> None:
    async def body() -> None:
        clock = FakeClock()
        store = make_store(clock)
        old = [await store.create(b"old") for _ in range(10)]
        clock.advance(TTL / 2)
        young = [await store.create(b"young") for _ in range(3)]
        assert await store.count() == 13
        await store.load(old[0])  # refreshed: survives the others of its batch
        clock.advance(TTL / 2)
        assert await store.count() == 4
        # The sweep dropped the expired states themselves, not just hid them.
        assert len(store._sessions) == 4
        for sid in [old[0], *young]:
            assert await store.load(sid)
        clock.advance(TTL)
        assert await store.count() == 0
        await store.create(b"new")
        assert len(store._sessions) == 1

    run(body)


# -- LRU eviction ------------------------------------------------------------------------------


def test_expired_sessions_make_room_before_any_eviction() -> None:
    async def body() -> None:
        clock = FakeClock()
        store = make_store(clock, max_sessions=2)
        a = await store.create(b"a")
        clock.advance(TTL / 2)
        b = await store.create(b"b")
        clock.advance(TTL / 2)  # a expired, b alive
        c = await store.create(b"c")
        assert await store.load(b) == b"b"  # not evicted: a's expiry freed the slot
        assert await store.load(c) == b"c"
        with pytest.raises(SessionNotFound):
            await store.load(a)

    run(body)


# -- locks -------------------------------------------------------------------------------------


def test_lock_serialises_critical_sections_on_one_id() -> None:
    async def body() -> None:
        store = make_store()
        sid = await store.create(b"0")
        inside = 0
        most_inside = 0
        order: list[int] = []

        async def worker(n: int) -> None:
            nonlocal inside, most_inside
            async with store.lock(sid):
                inside += 1
                most_inside = max(most_inside, inside)
                order.append(n)
                # A read-modify-write with awaits between the read and the write: without the
                # lock, the 20 workers would overwrite each other's increments.
                value = int(await store.load(sid))
                for _ in range(3):
                    await asyncio.sleep(0)
                await store.save(sid, str(value + 1).encode())
                inside -= 1

        await asyncio.gather(*(worker(n) for n in range(20)))
        assert most_inside == 1
        assert await store.load(sid) == b"20"
        assert order == list(range(20))  # FIFO: tasks entered in the order they asked
        assert store._locks == {}

    run(body)


def test_locks_on_different_ids_have_a_slot_each_and_leave_none() -> None:
    # That they do not block each other is in test_store_contract.py, for every store.
    async def body() -> None:
        store = make_store()
        a, b = await store.create(b"a"), await store.create(b"b")
        async with store.lock(a), store.lock(b):
            assert set(store._locks) == {a, b}
        assert store._locks == {}

    run(body)


def test_same_id_lock_blocks_until_release() -> None:
    async def body() -> None:
        store = make_store()
        sid = await store.create(b"s")
        release = asyncio.Event()
        entered_second = asyncio.Event()

        async def first() -> None:
            async with store.lock(sid):
                await release.wait()

        async def second() -> None:
            async with store.lock(sid):
                entered_second.set()

        t1 = asyncio.create_task(first())
        await asyncio.sleep(0)
        t2 = asyncio.create_task(second())
        for _ in range(10):
            await asyncio.sleep(0)
        assert not entered_second.is_set()
        assert len(store._locks) == 1 and store._locks[sid].users == 2
        release.set()
        await asyncio.gather(t1, t2)
        assert entered_second.is_set()
        assert store._locks == {}

    run(body)


def test_lock_table_does_not_grow_under_churn() -> None:
    async def body() -> None:
        store = make_store(max_sessions=10)
        for _ in range(1000):
            sid = await store.create(b"s")
            async with store.lock(sid):
                assert len(store._locks) == 1
                await store.save(sid, await store.load(sid) + b".")
                await store.delete(sid)
        assert store._locks == {}
        assert await store.count() == 0

    run(body)


def test_cancelled_waiter_leaves_no_lock_behind() -> None:
    async def body() -> None:
        store = make_store()
        sid = await store.create(b"s")
        release = asyncio.Event()

        async def holder() -> None:
            async with store.lock(sid):
                await release.wait()

        async def waiter() -> None:
            async with store.lock(sid):
                raise AssertionError("a cancelled waiter must never enter")

        t1 = asyncio.create_task(holder())
        await asyncio.sleep(0)
        t2 = asyncio.create_task(waiter())
        await asyncio.sleep(0)
        t2.cancel()
        with pytest.raises(asyncio.CancelledError):
            await t2
        assert store._locks[sid].users == 1
        release.set()
        await t1
        assert store._locks == {}

        # An exception inside the section releases the lock too.
        with pytest.raises(ZeroDivisionError):
            async with store.lock(sid):
                1 / 0  # noqa: B018
        assert store._locks == {}
        async with store.lock(sid):  # and it can be taken again
            pass

    run(body)


def test_delete_under_a_held_lock_then_save_raises_not_found() -> None:
    async def body() -> None:
        store = make_store()
        sid = await store.create(b"s")
        loaded = asyncio.Event()
        deleted = asyncio.Event()
        outcome: list[str] = []

        async def request() -> None:
            async with store.lock(sid):
                state = await store.load(sid)
                loaded.set()
                await deleted.wait()
                try:
                    await store.save(sid, state + b"!")
                except SessionNotFound as exc:
                    outcome.append(exc.session_id)

        async def deleter() -> None:
            await loaded.wait()
            await store.delete(sid)  # DELETE does not wait for the lock; it must not break it
            deleted.set()

        await asyncio.gather(request(), deleter())
        assert outcome == [sid]
        assert store._locks == {}
        with pytest.raises(SessionNotFound):
            await store.load(sid)  # the save did not resurrect it
        assert await store.count() == 0

    run(body)


def test_eviction_and_expiry_under_a_held_lock_then_save_raises_not_found() -> None:
    async def body() -> None:
        clock = FakeClock()
        store = make_store(clock, max_sessions=1)
        sid = await store.create(b"s")
        async with store.lock(sid):
            await store.load(sid)
            await store.create(b"other")  # evicts sid: the store holds one session
            with pytest.raises(SessionNotFound):
                await store.save(sid, b"late")

        other = await store.create(b"o")
        async with store.lock(other):
            await store.load(other)
            clock.advance(TTL)
            with pytest.raises(SessionNotFound):
                await store.save(other, b"late")
        assert store._locks == {}

    run(body)
