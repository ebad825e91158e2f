"""The SessionStore contract, run on every implementation: in memory and in a real Redis.

Real clocks here (a Redis keeps its own time), so the TTL tests sleep, with margins that only
make a session more expired when the machine is slow. The in-memory store's fake-clock tests
(exact TTL edges, sweeps, internals) stay in test_store.py.
"""

from __future__ import annotations

import asyncio
import re
import time
from typing import Any

import pytest

from service.sessions import (
    SessionInfo,
    SessionLimitReached,
    SessionNotFound,
    SessionStore,
)
from tests.service.sessions.stores import Stores

# -- basics ------------------------------------------------------------------------------------


def test_round_trip_create_load_save_delete(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make()
        assert isinstance(store, SessionStore)
        await store.ping()
        sid = await store.create(b"state-0", owner="robot-7")
        assert await store.load(sid) == b"state-0"
        await store.save(sid, b"state-1")
        assert await store.load(sid) == b"state-1"
        info = await store.info(sid)
        assert isinstance(info, SessionInfo)
        assert (info.session_id, info.owner) == (sid, "robot-7")
        assert info.created <= info.last_used
        assert (await store.count(), await store.count("robot-7")) == (1, 1)
        await store.delete(sid)
        assert (await store.count(), await store.count("robot-7")) == (0, 0)
        for call in (store.load(sid), store.save(sid, b"x"), store.delete(sid), store.info(sid)):
            with pytest.raises(SessionNotFound) as exc:
                await call
            assert exc.value.session_id == sid

    stores.run(body)


def test_owner_defaults_to_none_and_empty_state_is_fine(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make()
        sid = await store.create(b"")
        assert await store.load(sid) == b""
        assert (await store.info(sid)).owner is None
        await store.save(sid, b"")
        assert await store.load(sid) == b""

    stores.run(body)


def test_binary_state_survives_byte_for_byte(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make()
        blob = bytes(range(256)) * 64 + b"\x00\r\n"
        sid = await store.create(blob, owner="ünïcode owner:with colons")
        assert await store.load(sid) == blob
        assert (await store.info(sid)).owner == "ünïcode owner:with colons"
        assert await store.count("ünïcode owner:with colons") == 1

    stores.run(body)


def test_store_keeps_its_own_immutable_copy(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make()
        buf = bytearray(b"abc")
        sid = await store.create(buf)
        buf[0] = ord("X")
        loaded = await store.load(sid)
        assert loaded == b"abc"
        assert type(loaded) is bytes
        buf2 = bytearray(b"def")
        await store.save(sid, memoryview(buf2))
        buf2[:] = b"zzz"
        assert await store.load(sid) == b"def"

    stores.run(body)


@pytest.mark.parametrize("bad", ["a string", 5, [1, 2, 3], None])
def test_non_bytes_state_is_rejected(stores: Stores, bad: Any) -> None:
    async def body() -> None:
        store = stores.make()
        with pytest.raises(TypeError, match=f"state must be bytes, got {type(bad).__name__}"):
            await store.create(bad)
        sid = await store.create(b"ok")
        with pytest.raises(TypeError, match=f"state must be bytes, got {type(bad).__name__}"):
            await store.save(sid, bad)
        assert await store.load(sid) == b"ok"
        assert await store.count() == 1

    stores.run(body)


def test_ids_are_unique_long_and_url_safe(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make(max_sessions=300)
        ids = [await store.create(b"s") for _ in range(300)]
        assert len(set(ids)) == 300
        assert all(len(i) >= 22 for i in ids)
        assert all(re.fullmatch(r"[A-Za-z0-9_-]+", i) for i in ids)
        assert await store.count() == 300  # none evicted at exactly max_sessions

    stores.run(body)


def test_close_is_idempotent_and_later_calls_fail(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make()
        sid = await store.create(b"s")
        await store.close()
        await store.close()
        for call in (store.load(sid), store.count(), store.create(b"x"), store.ping()):
            with pytest.raises(RuntimeError, match="session store is closed"):
                await call
        with pytest.raises(RuntimeError, match="session store is closed"):
            store.lock(sid)

    stores.run(body)


# -- idle TTL (real time) ----------------------------------------------------------------------


def test_idle_sessions_expire_and_load_save_refresh_the_ttl(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make(ttl_s=1.0)
        kept = await store.create(b"kept", owner="o")
        idle = await store.create(b"idle", owner="o")
        for i in range(4):  # 1.2 s in all, never 1 s idle
            await asyncio.sleep(0.3)
            if i % 2:
                await store.load(kept)
            else:
                await store.save(kept, b"kept")
            if i == 1:
                await store.info(idle)  # alive 0.6 s after its creation; must not count as use
        for call in (store.load(idle), store.save(idle, b"x"), store.info(idle)):
            with pytest.raises(SessionNotFound):
                await call
        assert await store.load(kept) == b"kept"
        assert (await store.count(), await store.count("o")) == (1, 1)
        await asyncio.sleep(1.3)
        with pytest.raises(SessionNotFound):
            await store.save(kept, b"late")  # never resurrects
        with pytest.raises(SessionNotFound):
            await store.load(kept)
        assert (await store.count(), await store.count("o")) == (0, 0)

    stores.run(body)


# -- what a viewer reads: peek and list --------------------------------------------------------


def test_peek_reads_the_state_without_counting_as_use(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make(max_sessions=2)
        a = await store.create(b"a")
        b = await store.create(b"b")
        await store.load(b)
        assert await store.peek(a) == b"a"  # a stays the least recently used
        await store.create(b"c")
        with pytest.raises(SessionNotFound):
            await store.peek(a)
        assert await store.peek(b) == b"b"
        with pytest.raises(SessionNotFound):
            await store.peek("no-such-session")

    stores.run(body)


def test_list_is_newest_use_first_of_one_owner_or_all_and_bounded(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make()
        a = await store.create(b"a", owner="x")
        b = await store.create(b"b", owner="x")
        c = await store.create(b"c")
        d = await store.create(b"d", owner="y")
        await store.load(a)
        listed = await store.list()
        assert [i.session_id for i in listed] == [a, d, c, b]
        assert [i.owner for i in listed] == ["x", "y", None, "x"]
        for info in listed:
            assert info == await store.info(info.session_id)
        assert [i.session_id for i in await store.list()] == [a, d, c, b]  # listing is no use
        assert [i.session_id for i in await store.list("x")] == [a, b]
        assert [i.session_id for i in await store.list(limit=2)] == [a, d]
        assert await store.list("nobody") == []
        await store.delete(a)
        assert [i.session_id for i in await store.list("x")] == [b]

    stores.run(body)


def test_list_leaves_out_expired_sessions(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make(ttl_s=2.0)
        old = await store.create(b"old", owner="x")
        await asyncio.sleep(1.0)
        new = await store.create(b"new", owner="x")
        born = time.monotonic()
        # Polled until old (idle 2 s) is gone: then new has been idle about 1 s, a second short
        # of its TTL, however slow the machine was before.
        deadline = time.monotonic() + 10
        while len(await store.list("x")) == 2:
            assert time.monotonic() < deadline, "the old session never expired"
            await asyncio.sleep(0.02)
        assert [i.session_id for i in await store.list("x")] == [new]
        assert [i.session_id for i in await store.list()] == [new]
        assert old not in {i.session_id for i in await store.list()}
        assert time.monotonic() - born < 2.0  # the checks ran while new was live

    stores.run(body)


# -- LRU eviction and per-owner limits ---------------------------------------------------------


def test_lru_evicts_the_least_recently_used_not_the_oldest(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make(max_sessions=3)
        a = await store.create(b"a", owner="x")
        b = await store.create(b"b", owner="x")
        c = await store.create(b"c")
        await store.load(a)  # a is now the most recently used; b the least
        d = await store.create(b"d")
        assert await store.count() == 3
        assert await store.count("x") == 1  # the evicted b left its owner's count
        with pytest.raises(SessionNotFound):
            await store.load(b)
        await store.save(c, b"c2")  # save counts as use: a is now the LRU
        await store.info(d)  # info does not
        e = await store.create(b"e")
        for gone in (a, b):
            with pytest.raises(SessionNotFound):
                await store.info(gone)
        assert [await store.load(s) for s in (c, d, e)] == [b"c2", b"d", b"e"]
        assert await store.count("x") == 0

    stores.run(body)


def test_max_owned_refuses_the_owner_only_and_frees_up_on_delete(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make(max_sessions=100)
        mine = [await store.create(b"m", owner="me", max_owned=3) for _ in range(3)]
        with pytest.raises(SessionLimitReached) as exc:
            await store.create(b"m", owner="me", max_owned=3)
        assert (exc.value.owner, exc.value.limit) == ("me", 3)
        assert "3" in str(exc.value)
        assert await store.count("me") == 3
        # Other owners and unlimited creates are not affected.
        await store.create(b"y", owner="you", max_owned=3)
        await store.create(b"m", owner="me")  # no max_owned: no check (4 now)
        assert (await store.count("me"), await store.count("you"), await store.count()) == (4, 1, 5)
        with pytest.raises(SessionLimitReached):
            await store.create(b"m", owner="me", max_owned=4)
        await store.delete(mine[0])
        await store.create(b"m", owner="me", max_owned=4)
        assert await store.count("me") == 4
        assert await store.count("nobody") == 0

    stores.run(body)


def test_max_owned_without_owner_limits_all_sessions(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make(max_sessions=100)
        await store.create(b"a", owner="k")
        await store.create(b"b", max_owned=2)
        with pytest.raises(SessionLimitReached) as exc:
            await store.create(b"c", max_owned=2)
        assert (exc.value.owner, exc.value.limit) == (None, 2)
        assert await store.count() == 2

    stores.run(body)


def test_concurrent_creates_never_overshoot_max_owned(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make()

        async def attempt() -> bool:
            try:
                await store.create(b"s", owner="k", max_owned=5)
            except SessionLimitReached:
                return False
            return True

        results = await asyncio.gather(*(attempt() for _ in range(20)))
        assert sum(results) == 5
        assert await store.count("k") == 5

    stores.run(body)


# -- locks -------------------------------------------------------------------------------------


def test_lock_serialises_read_modify_write_on_one_id(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make()
        sid = await store.create(b"0")
        inside = most_inside = 0

        async def worker() -> None:
            nonlocal inside, most_inside
            async with store.lock(sid):
                inside += 1
                most_inside = max(most_inside, inside)
                value = int(await store.load(sid))
                await asyncio.sleep(0.002)  # without the lock, others would write meanwhile
                await store.save(sid, str(value + 1).encode())
                inside -= 1

        await asyncio.gather(*(worker() for _ in range(20)))
        assert most_inside == 1
        assert await store.load(sid) == b"20"

    stores.run(body)


def test_locks_on_different_ids_do_not_block_each_other(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make()
        a, b = await store.create(b"a"), await store.create(b"b")
        a_in, b_in = asyncio.Event(), asyncio.Event()

        async def hold(sid: str, mine: asyncio.Event, other: asyncio.Event) -> None:
            async with store.lock(sid):
                mine.set()
                # Returns only if both sections are open at once.
                await asyncio.wait_for(other.wait(), timeout=2.0)

        await asyncio.gather(hold(a, a_in, b_in), hold(b, b_in, a_in))

    stores.run(body)


def test_lock_is_released_on_error_and_can_be_taken_again(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make()
        sid = await store.create(b"s")
        with pytest.raises(ZeroDivisionError):
            async with store.lock(sid):
                1 / 0  # noqa: B018

        async def save_again() -> None:
            async with store.lock(sid):
                await store.save(sid, b"again")

        await asyncio.wait_for(save_again(), 2.0)
        assert await store.load(sid) == b"again"

    stores.run(body)


def test_delete_under_a_held_lock_then_save_raises_not_found(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make()
        sid = await store.create(b"s", owner="o")
        async with store.lock(sid):
            state = await store.load(sid)
            await store.delete(sid)  # DELETE does not wait for the lock here
            with pytest.raises(SessionNotFound):
                await store.save(sid, state + b"!")
        with pytest.raises(SessionNotFound):
            await store.load(sid)  # the save did not resurrect it
        assert (await store.count(), await store.count("o")) == (0, 0)

    stores.run(body)


def test_eviction_under_a_held_lock_then_save_raises_not_found(stores: Stores) -> None:
    async def body() -> None:
        store = stores.make(max_sessions=1)
        sid = await store.create(b"s")
        async with store.lock(sid):
            await store.load(sid)
            other = await store.create(b"other")  # evicts sid: the store holds one session
            with pytest.raises(SessionNotFound):
                await store.save(sid, b"late")
        assert await store.load(other) == b"other"
        assert await store.count() == 1

    stores.run(body)
