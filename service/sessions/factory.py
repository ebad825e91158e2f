"""Open the session store that ``Settings.session_store`` names, and say how it answers.

A store setting that cannot work is refused here, at start-up, in one line naming the variable
(``StoreSettingError``): an unknown scheme, a URL that does not parse, a Redis URL without a
host, a port that is no port, a path that is no database number, an option redis-py does not
take. The URL's password never appears in a message. A Redis that does not answer is no
setting error (it may come up after the server): ``probe_store`` says so in one line at
start-up, and until it answers /readyz and the session routes answer 503.
"""

from __future__ import annotations

import asyncio
import re
from urllib.parse import urlsplit

from service.config import Settings
from service.sessions.store import InMemorySessionStore, SessionStore, SessionStoreUnavailable

#: URL schemes redis-py's ``Redis.from_url`` accepts.
REDIS_SCHEMES = ("redis://", "rediss://", "unix://")
VARIABLE = "VLV_SESSION_STORE"
_DATABASE = re.compile(r"/?\d*")
_UNKNOWN_OPTION = re.compile(r"unexpected keyword argument '([^']+)'")


class StoreSettingError(ValueError):
    """VLV_SESSION_STORE cannot work; the message is one line that names it (no password)."""


def open_store(settings: Settings) -> SessionStore:
    """``memory``: this process's :class:`InMemorySessionStore`; a Redis URL: a shared store.

    Raises :class:`StoreSettingError` (a ``ValueError``) for anything else, so a typo fails at
    start-up, not on the first request. Nothing connects to Redis here.
    """
    where = settings.session_store.strip()
    if where == "memory":
        return InMemorySessionStore(
            ttl_s=settings.session_ttl_s, max_sessions=settings.max_sessions
        )
    if not where.lower().startswith(REDIS_SCHEMES):
        raise _refused(where, "must be 'memory' or a redis://, rediss:// or unix:// URL")
    check_redis_url(where)
    try:
        from service.sessions.redis_store import RedisSessionStore
    except ImportError as exc:  # redis-py is the optional extra "redis"
        raise _refused(
            where,
            "needs redis-py: pip install 'redis>=5.0', or from the repository root "
            f"pip install -e '.[redis]' ({exc})",
        ) from exc
    try:
        return RedisSessionStore.from_url(
            where,
            ttl_s=settings.session_ttl_s,
            max_sessions=settings.max_sessions,
            prefix=settings.session_key_prefix,
            lock_timeout_s=settings.session_lock_timeout_s,
        )
    except TypeError as exc:  # an option in the query that redis-py's connections do not take
        unknown = _UNKNOWN_OPTION.search(str(exc))
        why = f"unknown option {unknown.group(1)!r}" if unknown else str(exc)
        raise _refused(where, f"{why} in the URL's query") from None
    except Exception as exc:  # redis-py's ValueError or RedisError for a value it cannot use
        raise _refused(where, _one_line(str(exc))) from None


def check_redis_url(url: str) -> None:
    """StoreSettingError unless ``url`` names a Redis the way redis-py reads it, exactly.

    redis-py reads a missing host as localhost and ignores a path that is no number (so
    ``redis://h/sessions`` would quietly use database 0): both are refused here.
    """
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError as exc:  # a port that is no number or out of range, a broken [IPv6]
        raise _refused(url, f"not a usable URL: {_one_line(str(exc))}") from None
    if parts.scheme.lower() == "unix":
        if not parts.path:
            raise _refused(url, "names no socket path (unix:///path/to/redis.sock)")
        return
    if not parts.hostname:
        raise _refused(url, "names no host (redis://HOST:PORT/DATABASE)")
    if port == 0:
        raise _refused(url, "port 0 is no Redis port")
    if not _DATABASE.fullmatch(parts.path):
        raise _refused(url, f"the path must be a database number (/0, /1, ...), got {parts.path!r}")


async def probe_store(store: SessionStore, timeout_s: float) -> str | None:
    """None when the store answers within ``timeout_s``; else one line saying why not."""
    try:
        await asyncio.wait_for(store.ping(), timeout_s)
    except SessionStoreUnavailable as exc:
        return _one_line(str(exc))
    except asyncio.TimeoutError:  # not TimeoutError before 3.11
        return f"no answer within {timeout_s:g} s"
    return None


def shown(url: str) -> str:
    """``url`` with its password (if any) replaced by ``***``, for messages and logs."""
    scheme, sep, rest = url.partition("://")
    netloc = re.split(r"[/?#]", rest, maxsplit=1)[0]
    userinfo, at, host = netloc.rpartition("@")
    if sep and at and ":" in userinfo:
        name = userinfo.partition(":")[0]
        url = f"{scheme}://{name}:***@{host}{rest[len(netloc) :]}"
    return re.sub(r"([?&]password=)[^&#]*", r"\1***", url)


def _refused(url: str, why: str) -> StoreSettingError:
    return StoreSettingError(f"{VARIABLE}={shown(url)!r}: {why}")


def _one_line(text: str) -> str:
    return " ".join(text.split())
