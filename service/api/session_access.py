"""How the routes read a stored session: who may (``check_owner``), and how often what is made
of it is made again (``ChangeCache``, keyed by ``change_token``)."""

from __future__ import annotations

import contextlib
from collections import OrderedDict
from typing import Any

from service.sessions import SessionCorrupt, SessionInfo, SessionNotFound, SessionStore


async def check_owner(store: SessionStore, session_id: str, principal: str | None) -> SessionInfo:
    """The session's info, or 404 SESSION_NOT_FOUND (exactly as for an unknown id) unless the
    caller owns the session; SessionCorrupt (409 SESSION_CORRUPT) for an entry whose metadata
    does not read, unless it names another owner (404 then, as for any other key's session).

    Without keys every session's owner and every caller's principal are None. An owner never
    changes, so checking once before the lock is enough.
    """
    try:
        info = await store.info(session_id)
    except SessionCorrupt as exc:
        if exc.owner_known and exc.owner != principal:
            raise SessionNotFound(session_id) from None
        raise
    if info.owner != principal:
        raise SessionNotFound(session_id)
    return info


async def check_may_delete(store: SessionStore, session_id: str, principal: str | None) -> None:
    """As :func:`check_owner`, but an entry whose metadata does not read may be deleted: by its
    owner when the entry names one that reads, else by any caller that knows its id (no one
    else can use such an entry, and an id is a 128-bit secret)."""
    with contextlib.suppress(SessionCorrupt):
        await check_owner(store, session_id, principal)


def change_token(info: SessionInfo) -> str:
    """A token that moves at every load and save of the session (its last use, in µs)."""
    return f"{round(info.last_used * 1e6):x}"


class ChangeCache:
    """What was made of a session, by (session, change), the last ``size`` of them: the live
    views drawn (so a poll that sends no If-None-Match, or any map_version, costs a lookup, not
    another planning pass over the map) and the list's summaries (so the index's polls do not
    read every listed session's whole state)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._made: OrderedDict[tuple[str, str], dict[str, Any]] = OrderedDict()

    def get(self, session_id: str, changed: str) -> dict[str, Any] | None:
        made = self._made.get((session_id, changed))
        if made is not None:
            self._made.move_to_end((session_id, changed))
        return made

    def put(self, session_id: str, changed: str, made: dict[str, Any]) -> None:
        self._made[(session_id, changed)] = made
        while len(self._made) > self.size:
            self._made.popitem(last=False)
