"""Sessions in Redis: one store that several server processes (replicas) share.

Any replica can serve any session because the whole policy state (graph, heap, map) is the
opaque ``bytes`` of ``SessionState.to_bytes()``, kept in Redis; a replica holds nothing between
requests, so one that is killed (SIGKILL) or restarted loses no session.

Layout (every key starts with ``prefix``; ``vlv:`` by default):

* ``{prefix}s:{id}``: a hash ``state``, ``owner`` (absent for none), ``created``, ``last_used``
  (integer microseconds of Redis's clock). Its Redis TTL (``PEXPIRE``) is the idle TTL, reset by
  every load and save: Redis itself forgets an idle session, whichever replica touched it last.
* ``{prefix}lru``: a sorted set of ids scored by last use (LRU order for ``max_sessions``).
* ``{prefix}o:{owner}``: the same for one owner's sessions (``count(owner)``, ``max_owned``).
* ``{prefix}lock:{id}``: a session's lock (a token with a lease, see below).

Time comes from Redis (``TIME`` inside the scripts), never from a replica, so replicas whose
clocks disagree still agree on the LRU order, on expiry and on ``created``/``last_used``.

Accounting: every change (create, load, save, delete, LRU eviction) is one Lua script, so the
hash and its set members change together and two replicas never interleave inside one. Expired
hashes leave their set members behind; since a member's score is its last use and the TTL is
idle time, members scored ``< now - ttl`` are exactly the dead ones, and ``create``/``count``
trim them lazily with one ``ZREMRANGEBYSCORE``. The sets get the TTL too (reset on each touch:
when the most recent member is dead, all are), so nothing outlives the sessions. ``create`` is
one script: trim, check ``max_owned``, evict the LRU while at ``max_sessions``, write; so two
replicas can never both pass a limit check.

Locks: ``SET NX PX`` with a random token (redis-py's ``Lock``; release and renewal are Lua
scripts that check the token). The lease (``lock_timeout_s``) bounds how long a dead holder
(SIGKILL) keeps a session locked. A live holder renews its lease every third of it, so a slow
request keeps its lock; if the lease lapses anyway (Redis unreachable or the event loop stalled
for a whole lease) another replica may enter, and then the first holder's ``save`` is fenced:
it checks the lock still holds its token, in the same script as the write, and raises
:class:`SessionStoreUnavailable` instead of overwriting the newer state. Waiters poll every
``LOCK_POLL_S`` (not FIFO, unlike the in-memory store) and give up after ``lock_wait_s``
(default: two leases) with :class:`SessionStoreUnavailable`, never waiting forever. A request
cancelled (client gone) while its ``SET`` is in flight may leave a lock to its lease.

Failures: connection errors, timeouts, a read-only replica, an out-of-memory Redis or one without
the database the URL names raise :class:`SessionStoreUnavailable` (503
``SESSION_STORE_UNAVAILABLE``). The client retries twice with a short backoff, so a blip does
not fail a request; every script is safe to run twice (``create`` recognises its own write; a
repeated ``delete`` answers not found).

Bad entries: a session key that is not a hash, a hash without its state, or ``created``,
``last_used`` or ``owner`` that do not read (a partial write, a bug, an edit by hand) raise
:class:`SessionCorrupt` from ``info``, ``load``, ``peek`` and ``save``, which touch nothing;
``list`` leaves such entries out (logged), LRU eviction and ``delete`` remove them like any
other. An entry that no longer names its owner leaves its member in the owner's set, which
ages out with the idle TTL as an expired session's does.

Deployment: one Redis (or a primary), not Redis Cluster (the scripts name keys they compute).
Use ``maxmemory-policy noeviction``: a Redis that evicts keys on its own would evict sessions
(and the sets that count them) behind the store's back. Sessions survive a replica's restart
always, and a Redis restart only with Redis persistence (AOF or RDB) turned on.
"""

from __future__ import annotations

import asyncio
import contextlib
import contextvars
import logging
import math
import secrets
from collections.abc import AsyncIterator, Iterator
from contextlib import AbstractAsyncContextManager

import redis.asyncio as aioredis
from redis.asyncio.lock import Lock
from redis.asyncio.retry import Retry
from redis.backoff import ExponentialBackoff
from redis.exceptions import ConnectionError as RedisConnectionError
from redis.exceptions import (
    LockNotOwnedError,
    OutOfMemoryError,
    ReadOnlyError,
    RedisError,
    ResponseError,
)
from redis.exceptions import TimeoutError as RedisTimeoutError

from service.sessions.redis_scripts import COUNT, CREATE, DELETE, INFO, LIST, LOAD, PEEK, SAVE
from service.sessions.store import (
    ID_BYTES,
    MAX_LOCK_TIMEOUT_S,
    SessionCorrupt,
    SessionInfo,
    SessionLimitReached,
    SessionNotFound,
    SessionStore,
    SessionStoreUnavailable,
    _frozen,
    check_ttl,
)

log = logging.getLogger("service.sessions")

#: Seconds between a waiter's attempts to take a held lock.
LOCK_POLL_S = 0.02

_UNAVAILABLE = (RedisConnectionError, RedisTimeoutError, ReadOnlyError, OutOfMemoryError)
#: What Redis answers a new connection's set-up with when the URL names a database it lacks.
_REFUSED_SETUP = ("DB index is out of range",)

#: Lock tokens the current task holds, by lock key: what ``save`` fences with.
_HELD: contextvars.ContextVar[dict[str, str]] = contextvars.ContextVar("vlv_session_locks")


class RedisSessionStore(SessionStore):
    """Sessions in one Redis that every replica shares (see the module docstring).

    ttl_s: idle time after which Redis forgets a session (millisecond resolution).
    max_sessions: creating one more evicts the least recently used session (of all owners).
    prefix: starts every key, so several deployments (or tests) can share one Redis.
    lock_timeout_s: lease of a session lock; a holder that died frees it after this long.
    lock_wait_s: how long ``lock`` waits for a held lock; default ``2 * lock_timeout_s``.
    """

    def __init__(
        self,
        client: aioredis.Redis,
        *,
        ttl_s: float = 3600.0,
        max_sessions: int = 1000,
        prefix: str = "vlv:",
        lock_timeout_s: float = 30.0,
        lock_wait_s: float | None = None,
    ) -> None:
        check_ttl(ttl_s)
        if max_sessions < 1:
            raise ValueError(f"max_sessions must be >= 1, got {max_sessions}")
        if not prefix:
            raise ValueError("prefix must not be empty")
        if not 0 < lock_timeout_s <= MAX_LOCK_TIMEOUT_S:  # also rejects NaN
            raise ValueError(
                f"lock_timeout_s must be > 0 and at most {MAX_LOCK_TIMEOUT_S:g}, "
                f"got {lock_timeout_s}"
            )
        lock_wait_s = 2.0 * lock_timeout_s if lock_wait_s is None else lock_wait_s
        if not 0 < lock_wait_s < math.inf:
            raise ValueError(f"lock_wait_s must be > 0 and finite, got {lock_wait_s}")
        self.ttl_s = float(ttl_s)
        self.max_sessions = int(max_sessions)
        self.prefix = prefix
        self.lock_timeout_s = float(lock_timeout_s)
        self.lock_wait_s = float(lock_wait_s)
        self._ttl_ms = max(1, math.ceil(self.ttl_s * 1000))
        self._redis = client
        self._lru = f"{prefix}lru"
        self._sprefix = f"{prefix}s:"
        self._oprefix = f"{prefix}o:"
        self._create = client.register_script(CREATE)
        self._load = client.register_script(LOAD)
        self._save = client.register_script(SAVE)
        self._delete = client.register_script(DELETE)
        self._count = client.register_script(COUNT)
        self._list = client.register_script(LIST)
        self._peek = client.register_script(PEEK)
        self._info = client.register_script(INFO)
        kwargs = client.connection_pool.connection_kwargs
        # For messages: where, without the URL's password.
        self._where = kwargs.get("path") or f"{kwargs.get('host')}:{kwargs.get('port')}"
        self._closed = False

    @classmethod
    def from_url(
        cls,
        url: str,
        *,
        ttl_s: float = 3600.0,
        max_sessions: int = 1000,
        prefix: str = "vlv:",
        lock_timeout_s: float = 30.0,
        lock_wait_s: float | None = None,
        socket_timeout_s: float = 5.0,
        connect_timeout_s: float = 2.0,
    ) -> RedisSessionStore:
        """A store on its own connection pool to ``url`` (redis://, rediss:// or unix://).

        Nothing connects yet: a Redis that is down makes calls (and /readyz) fail, not this.
        The URL's options are checked now, though (one connection is made, not connected): one
        redis-py does not take raises ``TypeError``, a value it cannot use ``ValueError`` or
        ``RedisError``, where otherwise every request would fail on them.
        socket_timeout_s: longest wait for one reply; connect_timeout_s: for one connection.
        """
        client = aioredis.Redis.from_url(
            url,
            socket_timeout=socket_timeout_s,
            socket_connect_timeout=connect_timeout_s,
            retry=Retry(ExponentialBackoff(cap=0.2, base=0.02), retries=2),
        )
        client.connection_pool.make_connection()
        return cls(
            client,
            ttl_s=ttl_s,
            max_sessions=max_sessions,
            prefix=prefix,
            lock_timeout_s=lock_timeout_s,
            lock_wait_s=lock_wait_s,
        )

    # -- SessionStore ---------------------------------------------------------------------------

    async def create(
        self, state: bytes, owner: str | None = None, *, max_owned: int | None = None
    ) -> str:
        """Store a new session and return its fresh id (see :meth:`SessionStore.create`)."""
        state = _frozen(state)
        self._check_open()
        owner_key = self._lru if owner is None else self._oprefix + owner
        for _ in range(3):  # a second try already means a 2**-128 event
            session_id = secrets.token_urlsafe(ID_BYTES)
            with self._mapped():
                created = await self._create(
                    keys=[self._sprefix + session_id, self._lru, owner_key],
                    args=[
                        session_id,
                        state,
                        owner or "",
                        "0" if owner is None else "1",
                        self._ttl_ms,
                        self.max_sessions,
                        -1 if max_owned is None else max_owned,
                        self._sprefix,
                        self._oprefix,
                    ],
                )
            if created == 1:
                return session_id
            if created == -1:
                assert max_owned is not None
                raise SessionLimitReached(owner, max_owned)
        raise RuntimeError("three fresh random session ids were all taken")

    async def load(self, session_id: str) -> bytes:
        """Return the session's state and refresh its TTL (see :meth:`SessionStore.load`)."""
        self._check_open()
        with self._mapped():
            state = await self._load(
                keys=[self._sprefix + session_id, self._lru],
                args=[session_id, self._ttl_ms, self._oprefix],
            )
        return _state(session_id, state)

    async def save(self, session_id: str, state: bytes) -> None:
        """Replace the session's state and refresh its TTL (see :meth:`SessionStore.save`).

        Inside ``lock(session_id)``, raises :class:`SessionStoreUnavailable` (and writes
        nothing) when the lock's lease lapsed and so another holder may have saved meanwhile.
        """
        state = _frozen(state)
        self._check_open()
        lock_key = self._lock_key(session_id)
        token = _HELD.get({}).get(lock_key, "")
        with self._mapped():
            saved = await self._save(
                keys=[self._sprefix + session_id, self._lru, lock_key],
                args=[session_id, self._ttl_ms, self._oprefix, state, token],
            )
        if saved == 0:
            raise SessionNotFound(session_id)
        if saved == -2:
            raise SessionCorrupt(session_id, "the entry is not a hash", owner_known=False)
        if saved == -1:
            raise SessionStoreUnavailable(
                f"the lock of session {session_id} lapsed before its state was saved "
                f"(lease {self.lock_timeout_s:g} s); the update was dropped, retry it"
            )

    async def peek(self, session_id: str) -> bytes:
        """Return the session's state, not counting as use (see :meth:`SessionStore.peek`)."""
        self._check_open()
        with self._mapped():
            state = await self._peek(keys=[self._sprefix + session_id])
        return _state(session_id, state)

    async def delete(self, session_id: str) -> None:
        """Remove the session (see :meth:`SessionStore.delete`)."""
        self._check_open()
        with self._mapped():
            deleted = await self._delete(
                keys=[self._sprefix + session_id, self._lru], args=[session_id, self._oprefix]
            )
        if not deleted:
            raise SessionNotFound(session_id)

    async def info(self, session_id: str) -> SessionInfo:
        """Return the session's metadata (see :meth:`SessionStore.info`)."""
        self._check_open()
        with self._mapped():
            found = await self._info(keys=[self._sprefix + session_id])
        if found is None:
            raise SessionNotFound(session_id)
        if found[0] != b"hash":
            raise SessionCorrupt(
                session_id, f"the entry is a Redis {_text(found[0])}, not a hash", owner_known=False
            )
        return _info(session_id, *found[1:])

    def lock(self, session_id: str) -> AbstractAsyncContextManager[None]:
        """Hold the session's lock in Redis, across processes (see :meth:`SessionStore.lock`).

        Raises :class:`SessionStoreUnavailable` after ``lock_wait_s`` without the lock.
        """
        self._check_open()
        return self._locked(session_id)

    async def count(self, owner: str | None = None) -> int:
        """Return how many sessions are live (see :meth:`SessionStore.count`)."""
        self._check_open()
        key = self._lru if owner is None else self._oprefix + owner
        with self._mapped():
            return int(await self._count(keys=[key], args=[self._ttl_ms]))

    async def list(self, owner: str | None = None, limit: int = 100) -> list[SessionInfo]:
        """The live sessions, newest use first (see :meth:`SessionStore.list`)."""
        self._check_open()
        key = self._lru if owner is None else self._oprefix + owner
        with self._mapped():
            flat = await self._list(keys=[key], args=[self._ttl_ms, int(limit), self._sprefix])
        found = []
        for sid, kind, who, created, last_used in zip(*[iter(flat)] * 5, strict=True):
            try:
                if kind != b"hash":
                    raise SessionCorrupt(_text(sid), f"the entry is a Redis {_text(kind)}")
                found.append(_info(_text(sid), who or None, created or None, last_used or None))
            except SessionCorrupt as exc:
                log.warning("listing skipped session %s: %s", _short(exc.session_id), exc.reason)
        return found

    async def ping(self) -> None:
        """Raise :class:`SessionStoreUnavailable` unless Redis answers now."""
        self._check_open()
        with self._mapped():
            await self._redis.ping()

    async def close(self) -> None:
        """Close the connection pool; sessions stay in Redis (see :meth:`SessionStore.close`)."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(RedisError, OSError):
            await self._redis.aclose()

    # -- internals ------------------------------------------------------------------------------

    def _lock_key(self, session_id: str) -> str:
        return f"{self.prefix}lock:{session_id}"

    @contextlib.asynccontextmanager
    async def _locked(self, session_id: str) -> AsyncIterator[None]:
        key = self._lock_key(session_id)
        token = secrets.token_hex(16)
        lock = Lock(
            self._redis,
            key,
            timeout=self.lock_timeout_s,
            sleep=LOCK_POLL_S,
            blocking_timeout=self.lock_wait_s,
            thread_local=False,
        )
        with self._mapped():
            acquired = await lock.acquire(token=token)
        if not acquired:
            raise SessionStoreUnavailable(
                f"session {session_id} stayed locked for {self.lock_wait_s:g} s; retry later"
            )
        held = _HELD.get({})
        _HELD.set({**held, key: token})
        renewer = asyncio.create_task(self._renew(lock, session_id), name=f"renew-{key}")
        try:
            yield
        finally:
            renewer.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await renewer
            _HELD.set(held)
            try:
                await lock.release()
            except RedisError as exc:
                # The body's outcome stands: a lapsed lease is someone else's now, and one we
                # could not release frees itself after the lease.
                log.warning("session %s: lock not released: %s", session_id, exc)

    async def _renew(self, lock: Lock, session_id: str) -> None:
        """Reset the lease every third of it while the holder works; ends when cancelled."""
        while True:
            await asyncio.sleep(self.lock_timeout_s / 3)
            try:
                await lock.reacquire()
            except LockNotOwnedError:
                log.warning("session %s: the lock's lease lapsed while held", session_id)
                return  # the holder's save is fenced off
            except _UNAVAILABLE as exc:
                log.warning("session %s: could not renew the lock: %s", session_id, exc)

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("session store is closed")

    @contextlib.contextmanager
    def _mapped(self) -> Iterator[None]:
        """Turn Redis being unreachable (or refusing writes) into SessionStoreUnavailable."""
        try:
            yield
        except _UNAVAILABLE as exc:
            raise SessionStoreUnavailable(f"Redis at {self._where}: {exc}") from exc
        except ResponseError as exc:
            if not str(exc).startswith(_REFUSED_SETUP):
                raise
            # A connection's set-up (SELECT) refused: no request can be served, and no input
            # is to blame (the database comes from VLV_SESSION_STORE).
            raise SessionStoreUnavailable(f"Redis at {self._where}: {exc}") from exc


def _state(session_id: str, reply: bytes | list | None) -> bytes:
    """What LOAD and PEEK answer: the state, None for no such session, or the entry's type."""
    if reply is None:
        raise SessionNotFound(session_id)
    if isinstance(reply, list):
        what = "holds no state" if reply[0] == b"hash" else f"is a Redis {_text(reply[0])}"
        raise SessionCorrupt(session_id, f"the entry {what}", owner_known=False)
    return reply


def _info(
    session_id: str, owner: bytes | None, created: bytes | None, last_used: bytes | None
) -> SessionInfo:
    """A hash's fields as SessionInfo, or SessionCorrupt naming the first that does not read
    (with the owner when that one does)."""
    try:
        who = None if owner is None else owner.decode("utf-8")
    except UnicodeDecodeError:
        raise SessionCorrupt(session_id, "its owner is not UTF-8", owner_known=False) from None
    if who == "":
        raise SessionCorrupt(session_id, "its owner is empty", owner_known=False)
    times = []
    for name, raw in (("created", created), ("last_used", last_used)):
        if raw is None or not (raw.isdigit() and len(raw) <= 19):
            raise SessionCorrupt(session_id, f"its {name} is {_text(raw)!r}", owner=who)
        times.append(int(raw) / 1e6)
    return SessionInfo(session_id, who, times[0], times[1])


def _text(raw: bytes | None, limit: int = 40) -> str:
    """Bytes from Redis for a message: decoded leniently and cut short."""
    return "absent" if raw is None else raw[:limit].decode("utf-8", "replace")


def _short(session_id: str) -> str:
    """A session id for logs: its start only (without API keys an id is a credential)."""
    return session_id[:6] + "..."
