"""Session storage for the high-level policy: serialised states behind one async interface."""

from service.sessions.store import (
    ID_BYTES,
    InMemorySessionStore,
    SessionInfo,
    SessionNotFound,
    SessionStore,
)

__all__ = [
    "ID_BYTES",
    "InMemorySessionStore",
    "SessionInfo",
    "SessionNotFound",
    "SessionStore",
]
