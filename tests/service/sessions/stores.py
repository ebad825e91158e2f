"""Stores of one kind for one test: what the fixtures in conftest.py hand out.

A test body is an async function run by :meth:`Stores.run` on a fresh event loop (there is no
pytest-asyncio); the stores it makes with :meth:`Stores.make` are closed on that loop when the
body ends. Each test gets its own Redis key prefix, and its keys are deleted afterwards, so
tests share one Redis server (the session-wide ``redis_url`` fixture).
"""

from __future__ import annotations

import asyncio
import uuid
from collections.abc import Awaitable, Callable
from typing import Any

from service.sessions import InMemorySessionStore, SessionStore


class Stores:
    """Makes stores of one kind (``memory`` or ``redis``) for one test."""

    def __init__(self, kind: str, redis_url: str | None = None) -> None:
        self.kind = kind
        self.redis_url = redis_url
        self.prefix = f"test-{uuid.uuid4().hex}:"
        self._made: list[SessionStore] = []

    def make(self, **kwargs: Any) -> SessionStore:
        """A store; every Redis one of a test shares its data (same server, same prefix)."""
        kwargs.setdefault("ttl_s", 60.0)
        if self.kind == "memory":
            store: SessionStore = InMemorySessionStore(**kwargs)
        else:
            from service.sessions.redis_store import RedisSessionStore

            assert self.redis_url is not None
            kwargs.setdefault("prefix", self.prefix)
            store = RedisSessionStore.from_url(self.redis_url, **kwargs)
        self._made.append(store)
        return store

    def run(self, body: Callable[[], Awaitable[None]], timeout_s: float = 30.0) -> None:
        """Run ``body`` on a fresh event loop, bounded, then close every store it made."""

        async def main() -> None:
            try:
                await asyncio.wait_for(body(), timeout_s)
            finally:
                for store in self._made:
                    await store.close()
                self._made.clear()

        asyncio.run(main())

    def keys(self) -> list[bytes]:
        """Every Redis key under this test's prefix, sorted (synchronous, for assertions)."""
        import redis

        assert self.redis_url is not None
        with redis.Redis.from_url(self.redis_url, socket_timeout=5) as client:
            return sorted(client.scan_iter(match=f"{self.prefix}*", count=1000))

    def cleanup(self) -> None:
        if self.kind != "redis":
            return
        import redis

        assert self.redis_url is not None
        with redis.Redis.from_url(self.redis_url, socket_timeout=5) as client:
            keys = list(client.scan_iter(match=f"{self.prefix}*", count=1000))
            if keys:
                client.delete(*keys)
