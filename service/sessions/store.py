"""Session storage: opaque serialised policy states behind one async interface.

A session holds the high-level policy's state (graph, heap, map) between
``POST /v1/sessions/{id}/next_goal`` calls. The store never sees live objects: a caller loads
bytes, computes a new state and saves bytes back, so a store that keeps its data in another
process (Redis) can replace :class:`InMemorySessionStore` without changing any caller.

A request that reads, changes and writes a state must hold the session's lock for the whole
read-modify-write, or two concurrent requests on one session would lose one update::

    async with store.lock(session_id):
        state = await store.load(session_id)
        await store.save(session_id, step(state, request))
"""

from __future__ import annotations

import abc
import asyncio
import contextlib
import secrets
import time
from collections import OrderedDict
from collections.abc import AsyncIterator, Callable
from contextlib import AbstractAsyncContextManager
from dataclasses import dataclass

#: The longest idle TTL, seconds (a year): what a longer one would mean is no TTL, and Redis
#: keeps an expiry only up to a bound of its own.
MAX_TTL_S = 365 * 24 * 3600.0
#: The longest lease of a session lock, seconds: a holder that died keeps its session that long.
MAX_LOCK_TIMEOUT_S = 3600.0

#: Random bytes per session id: 128 bits, 22 URL-safe characters. Ids are the only credential
#: a session has until API keys arrive, so they must not be guessable.
ID_BYTES = 16


class SessionNotFound(KeyError):
    """The session id is unknown, expired, evicted or deleted.

    ``session_id`` carries the id so the HTTP layer can answer 404 ``SESSION_NOT_FOUND`` with it.
    """

    def __init__(self, session_id: str) -> None:
        super().__init__(session_id)
        self.session_id = session_id

    def __str__(self) -> str:
        # KeyError's own __str__ is the repr of its argument; a sentence reads better in logs.
        return f"session not found: {self.session_id}"


class SessionCorrupt(Exception):
    """The session's entry exists but the store cannot read its metadata (created, last_used,
    owner, or the entry's very shape): a partial write, a bug or a forgery.

    ``owner`` is the owner the entry names when that much is readable, and ``owner_known`` says
    whether it is: the HTTP layer still answers 404 to another key for an entry whose owner it
    can read (409 ``SESSION_CORRUPT`` to the owner), and ``delete`` removes such an entry.
    """

    def __init__(
        self, session_id: str, reason: str, *, owner: str | None = None, owner_known: bool = True
    ) -> None:
        super().__init__(f"session {session_id} is unreadable: {reason}")
        self.session_id = session_id
        self.reason = reason
        self.owner = owner
        self.owner_known = owner_known


class SessionLimitReached(Exception):
    """``create(..., max_owned=limit)`` refused: ``owner`` already has ``limit`` live sessions.

    ``owner`` is ``None`` when the limit counted every session (see :meth:`SessionStore.create`).
    """

    def __init__(self, owner: str | None, limit: int) -> None:
        self.owner = owner
        self.limit = limit
        whose = "in all" if owner is None else f"for owner {owner!r}"
        super().__init__(f"session limit reached: {limit} open sessions {whose}")


class SessionStoreUnavailable(Exception):
    """The store's backend (Redis) cannot be reached or did not answer in time.

    The operation may or may not have happened; the HTTP layer answers 503
    ``SESSION_STORE_UNAVAILABLE`` so the client retries later.
    """


@dataclass(frozen=True)
class SessionInfo:
    """Metadata of one session; ``created`` and ``last_used`` are wall-clock ``time.time()``."""

    session_id: str
    owner: str | None
    created: float
    last_used: float


class SessionStore(abc.ABC):
    """Where sessions live: ids mapped to serialised states, with idle expiry and per-id locks.

    Every operation on an id that is unknown, expired, evicted or deleted raises
    :class:`SessionNotFound`. ``load`` and ``save`` count as use: they refresh the idle TTL and
    the least-recently-used order; ``info`` does not. Implementations decide where state lives;
    callers must assume nothing beyond this interface (in particular, not that a lock or a state
    is local to the process). A store whose data lives elsewhere (Redis) may raise
    :class:`SessionStoreUnavailable` from any call, and :class:`SessionCorrupt` from a call on
    an entry it cannot read (which ``delete`` still removes). The states themselves are opaque
    here: whether they decode is the caller's business.
    """

    @abc.abstractmethod
    async def create(
        self, state: bytes, owner: str | None = None, *, max_owned: int | None = None
    ) -> str:
        """Store a new session and return its fresh, unguessable id.

        With ``max_owned``, raise :class:`SessionLimitReached` instead when ``count(owner)`` is
        already ``max_owned`` or more (``owner=None`` counts every session); the check and the
        write are one atomic step, so concurrent creates never overshoot. When the store is
        full (``max_sessions``), the least recently used session is evicted to make room.
        """

    @abc.abstractmethod
    async def load(self, session_id: str) -> bytes:
        """Return the session's state and refresh its idle TTL."""

    @abc.abstractmethod
    async def save(self, session_id: str, state: bytes) -> None:
        """Replace the session's state and refresh its idle TTL.

        Never resurrects a session: one deleted, evicted or expired since it was loaded raises
        :class:`SessionNotFound`.
        """

    @abc.abstractmethod
    async def peek(self, session_id: str) -> bytes:
        """Return the session's state without counting as use (a viewer's read): the idle TTL
        and the LRU order stay as they were, so watching a session never keeps it alive."""

    @abc.abstractmethod
    async def delete(self, session_id: str) -> None:
        """Remove the session, whatever its entry holds (a corrupt one included)."""

    @abc.abstractmethod
    async def info(self, session_id: str) -> SessionInfo:
        """Return the session's metadata without counting as use.

        Raises :class:`SessionCorrupt` for an entry whose metadata does not read.
        """

    @abc.abstractmethod
    def lock(self, session_id: str) -> AbstractAsyncContextManager[None]:
        """Return a context manager that holds the session's mutual-exclusion lock.

        ``async with store.lock(id)`` blocks while another holder of the same id is inside;
        different ids never block each other. The lock does not check that the session exists
        (the ``load`` inside does) and is not reentrant: taking it twice in one task deadlocks.
        """

    @abc.abstractmethod
    async def count(self, owner: str | None = None) -> int:
        """Return how many sessions are live (expired ones excluded), of ``owner`` when given."""

    @abc.abstractmethod
    async def list(self, owner: str | None = None, limit: int = 100) -> list[SessionInfo]:
        """The live sessions, most recently used first, at most ``limit`` of them; of
        ``owner`` when given (None: every session). Does not count as use. An entry whose
        metadata does not read is left out (and logged), never failing the list."""

    @abc.abstractmethod
    async def ping(self) -> None:
        """Raise :class:`SessionStoreUnavailable` if the backend cannot be reached now (/readyz)."""

    @abc.abstractmethod
    async def close(self) -> None:
        """Release the store's resources; idempotent. Later calls raise ``RuntimeError``."""


@dataclass
class _Entry:
    state: bytes
    owner: str | None
    created: float  # wall clock, for SessionInfo
    last_used: float  # wall clock, for SessionInfo
    touched: float  # the store's (monotonic) clock, for TTL


class _LockSlot:
    """An asyncio.Lock plus how many tasks hold or wait on it, so idle slots can be dropped."""

    __slots__ = ("lock", "users")

    def __init__(self) -> None:
        self.lock = asyncio.Lock()
        self.users = 0


class InMemorySessionStore(SessionStore):
    """Sessions in this process's memory: for one server process (one uvicorn worker).

    Not thread-safe: every method must be called from the one event loop that serves the
    requests. That is also what makes it correct without internal locking: no method awaits, so
    each runs to completion before another task can touch the store.

    Sessions sit in an OrderedDict ordered by last use (oldest first). Because the clock is
    monotonic, the expired sessions are always a prefix of that order, so the sweep is
    O(expired) and LRU eviction is O(1); no call but ``list`` (a viewer's, at most
    ``max_sessions`` entries) scans all sessions. Every call sweeps, so expired states do not
    linger in memory waiting for their ids to be used again.

    ttl_s: idle time after which a session that was neither loaded nor saved is gone.
    max_sessions: creating one more evicts the least recently used session.
    clock: monotonic seconds for the TTL (injectable for tests); ``wall_clock`` gives the
    ``created``/``last_used`` times that :meth:`info` reports.
    """

    def __init__(
        self,
        *,
        ttl_s: float = 3600.0,
        max_sessions: int = 1000,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        check_ttl(ttl_s)
        if max_sessions < 1:
            raise ValueError(f"max_sessions must be >= 1, got {max_sessions}")
        self.ttl_s = float(ttl_s)
        self.max_sessions = int(max_sessions)
        self._clock = clock
        self._wall_clock = wall_clock
        self._sessions: OrderedDict[str, _Entry] = OrderedDict()
        self._owned: dict[str, int] = {}  # live sessions per owner; owners with none are absent
        # Only ids that some task holds or waits on have a slot, so this stays as small as the
        # number of in-flight requests, however many sessions come and go.
        self._locks: dict[str, _LockSlot] = {}
        self._closed = False

    # -- SessionStore ---------------------------------------------------------------------------

    async def create(
        self, state: bytes, owner: str | None = None, *, max_owned: int | None = None
    ) -> str:
        """Store a new session and return its fresh id (see :meth:`SessionStore.create`)."""
        state = _frozen(state)
        now = self._sweep()
        # No await between this check and the write below: atomic on the one event loop.
        if max_owned is not None and self._count(owner) >= max_owned:
            raise SessionLimitReached(owner, max_owned)
        while len(self._sessions) >= self.max_sessions:
            self._pop_oldest()  # the least recently used
        session_id = secrets.token_urlsafe(ID_BYTES)
        while session_id in self._sessions:  # 2**-128 per pair; cheap enough to rule out anyway
            session_id = secrets.token_urlsafe(ID_BYTES)
        wall = self._wall_clock()
        self._sessions[session_id] = _Entry(state, owner, wall, wall, now)
        if owner is not None:
            self._owned[owner] = self._owned.get(owner, 0) + 1
        return session_id

    async def load(self, session_id: str) -> bytes:
        """Return the session's state and refresh its TTL (see :meth:`SessionStore.load`)."""
        entry = self._touch(session_id)
        # bytes are immutable, so handing out the stored object itself is safe.
        return entry.state

    async def save(self, session_id: str, state: bytes) -> None:
        """Replace the session's state and refresh its TTL (see :meth:`SessionStore.save`)."""
        state = _frozen(state)
        self._touch(session_id).state = state

    async def peek(self, session_id: str) -> bytes:
        """Return the session's state, not counting as use (see :meth:`SessionStore.peek`)."""
        return self._get(session_id).state

    async def delete(self, session_id: str) -> None:
        """Remove the session (see :meth:`SessionStore.delete`)."""
        self._get(session_id)
        self._disown(self._sessions.pop(session_id))
        # A lock slot of this id, if any, belongs to tasks still inside or waiting; it goes
        # when the last of them leaves, and their load/save raise SessionNotFound.

    async def info(self, session_id: str) -> SessionInfo:
        """Return the session's metadata (see :meth:`SessionStore.info`)."""
        entry = self._get(session_id)
        return SessionInfo(session_id, entry.owner, entry.created, entry.last_used)

    def lock(self, session_id: str) -> AbstractAsyncContextManager[None]:
        """Hold the session's lock (see :meth:`SessionStore.lock`); FIFO among waiters."""
        self._check_open()
        return self._locked(session_id)

    async def count(self, owner: str | None = None) -> int:
        """Return how many sessions are live (see :meth:`SessionStore.count`)."""
        self._sweep()
        return self._count(owner)

    async def list(self, owner: str | None = None, limit: int = 100) -> list[SessionInfo]:
        """The live sessions, newest use first (see :meth:`SessionStore.list`)."""
        self._sweep()
        found: list[SessionInfo] = []
        for session_id in reversed(self._sessions):  # most recently used first
            if len(found) >= limit:
                break
            entry = self._sessions[session_id]
            if owner is None or entry.owner == owner:
                found.append(SessionInfo(session_id, entry.owner, entry.created, entry.last_used))
        return found

    async def ping(self) -> None:
        """Always reachable: the sessions are in this process (see :meth:`SessionStore.ping`)."""
        self._check_open()

    async def close(self) -> None:
        """Drop every session (see :meth:`SessionStore.close`)."""
        self._closed = True
        self._sessions.clear()
        self._owned.clear()

    # -- internals ------------------------------------------------------------------------------

    @contextlib.asynccontextmanager
    async def _locked(self, session_id: str) -> AsyncIterator[None]:
        slot = self._locks.get(session_id)
        if slot is None:
            slot = self._locks[session_id] = _LockSlot()
        slot.users += 1
        try:
            # asyncio.Lock wakes waiters in arrival order and lets no newcomer barge in.
            async with slot.lock:
                yield
        finally:
            # Also runs when a waiter is cancelled before it got the lock. With no holder and
            # no waiter left, a fresh slot made later is indistinguishable from this one.
            slot.users -= 1
            if slot.users == 0 and self._locks.get(session_id) is slot:
                del self._locks[session_id]

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("session store is closed")

    def _sweep(self) -> float:
        """Drop the expired sessions (a prefix of the LRU order) and return the clock's now."""
        self._check_open()
        now = self._clock()
        sessions = self._sessions
        while sessions:
            oldest = next(iter(sessions.values()))
            if now - oldest.touched < self.ttl_s:
                break
            self._pop_oldest()
        return now

    def _pop_oldest(self) -> None:
        """Drop the least recently used session (expired or evicted)."""
        _, entry = self._sessions.popitem(last=False)
        self._disown(entry)

    def _disown(self, entry: _Entry) -> None:
        """Take a removed session off its owner's count."""
        if entry.owner is None:
            return
        left = self._owned[entry.owner] - 1
        if left:
            self._owned[entry.owner] = left
        else:
            del self._owned[entry.owner]

    def _count(self, owner: str | None) -> int:
        return len(self._sessions) if owner is None else self._owned.get(owner, 0)

    def _get(self, session_id: str) -> _Entry:
        self._sweep()
        entry = self._sessions.get(session_id)
        if entry is None:
            raise SessionNotFound(session_id)
        return entry

    def _touch(self, session_id: str) -> _Entry:
        """Return a live entry after marking it used now (TTL refreshed, moved to MRU end)."""
        now = self._sweep()
        entry = self._sessions.get(session_id)
        if entry is None:
            raise SessionNotFound(session_id)
        entry.touched = now
        entry.last_used = self._wall_clock()
        self._sessions.move_to_end(session_id)
        return entry


def check_ttl(ttl_s: float) -> None:
    """ValueError unless ``ttl_s`` is an idle TTL a store can keep: > 0, at most MAX_TTL_S."""
    if not 0 < ttl_s <= MAX_TTL_S:  # also rejects NaN
        raise ValueError(f"ttl_s must be > 0 and at most {MAX_TTL_S:g}, got {ttl_s}")


def _frozen(state: bytes) -> bytes:
    """Return an immutable copy of a bytes-like state; reject anything else."""
    # bytes(x) would also accept an int (x zero bytes) or an iterable of ints: refuse those.
    if not isinstance(state, bytes | bytearray | memoryview):
        raise TypeError(f"state must be bytes, got {type(state).__name__}")
    # bytes(b) of a bytes object returns the object itself: no copy, and none needed.
    return bytes(state)
