"""Open the session store that ``Settings.session_store`` names."""

from __future__ import annotations

from service.config import Settings
from service.sessions.store import InMemorySessionStore, SessionStore

#: URL schemes redis-py's ``Redis.from_url`` accepts.
REDIS_SCHEMES = ("redis://", "rediss://", "unix://")


def open_store(settings: Settings) -> SessionStore:
    """``memory``: this process's :class:`InMemorySessionStore`; a Redis URL: a shared store.

    Raises ``ValueError`` for anything else, so a typo fails at startup, not on the first request.
    """
    where = settings.session_store.strip()
    if where == "memory":
        return InMemorySessionStore(
            ttl_s=settings.session_ttl_s, max_sessions=settings.max_sessions
        )
    if where.startswith(REDIS_SCHEMES):
        try:
            from service.sessions.redis_store import RedisSessionStore
        except ImportError as exc:  # redis-py is the optional extra "redis"
            raise ValueError(
                f"VLV_SESSION_STORE={where!r} needs redis-py: pip install 'redis>=5.0', or from "
                f"the repository root pip install -e '.[redis]' ({exc})"
            ) from exc
        return RedisSessionStore.from_url(
            where,
            ttl_s=settings.session_ttl_s,
            max_sessions=settings.max_sessions,
            prefix=settings.session_key_prefix,
            lock_timeout_s=settings.session_lock_timeout_s,
        )
    raise ValueError(
        f"VLV_SESSION_STORE must be 'memory' or a redis://, rediss:// or unix:// URL, got {where!r}"
    )
