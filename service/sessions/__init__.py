"""Session storage for the high-level policy: serialised states behind one async interface."""

from service.sessions.store import (
    ID_BYTES,
    InMemorySessionStore,
    SessionCorrupt,
    SessionInfo,
    SessionLimitReached,
    SessionNotFound,
    SessionStore,
    SessionStoreUnavailable,
)

__all__ = [
    "ID_BYTES",
    "InMemorySessionStore",
    "SessionCorrupt",
    "SessionInfo",
    "SessionLimitReached",
    "SessionNotFound",
    "SessionStore",
    "SessionStoreUnavailable",
]
