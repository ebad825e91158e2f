"""The live view: a page that shows a session while a robot runs it, and the data it polls.

- ``GET /v1/sessions``: the caller's sessions (with API keys on, only the sessions of the
  caller's key), for the index page.
- ``GET /v1/sessions/{id}/live``: one session as the page draws it (the ``LiveView`` schema),
  with an ``ETag``: a poll that sends it back as ``If-None-Match`` gets ``304`` until the
  session changes. Reading it does not count as use, so a watched session still expires.
- ``GET /v1/sessions/{id}/view`` and ``GET /v1/view``: the pages. They hold no session data
  (the same bytes for any id, so they are served without a key, like ``/docs``); their script
  sends the key, which the page takes from its address's fragment (``#key=...``, which browsers
  never send to the server) or asks for, as an ``Authorization`` header.
"""

from __future__ import annotations

import asyncio
from collections import OrderedDict
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, FastAPI, Query, Request, Response
from fastapi.responses import HTMLResponse, JSONResponse
from starlette.staticfiles import StaticFiles

from service.api.deps import PrincipalDep, StoreDep
from service.api.routes.sessions import check_owner
from service.api.schemas import LiveView, SessionList, SessionSummary
from service.errors import error_responses
from service.pictures.live import live_view
from service.policy import SessionState
from service.sessions import SessionInfo, SessionNotFound

router = APIRouter(tags=["view"])
#: The pages: open, so the document gives them no security requirement (see install_view).
pages = APIRouter(tags=["view"])

PAGES = Path(__file__).resolve().parents[1] / "view"
ASSETS_URL = "/v1/view/assets"
INDEX_URL = "/v1/view"

#: The pages load only what this server serves; nothing reaches another host.
PAGE_HEADERS = {
    "Content-Security-Policy": "default-src 'none'; script-src 'self'; style-src 'self'; "
    "img-src 'self' data:; connect-src 'self'; base-uri 'none'; form-action 'none'; "
    "frame-ancestors 'none'",
    "Referrer-Policy": "no-referrer",
    "X-Content-Type-Options": "nosniff",
    "Cache-Control": "no-cache",
}


@router.get(
    "/v1/sessions",
    response_model=SessionList,
    responses=error_responses(422, 503),
)
async def list_sessions(
    request: Request,
    store: StoreDep,
    principal: PrincipalDep,
    limit: Annotated[int, Query(ge=1, le=500, description="At most this many.")] = 100,
) -> SessionList:
    """The caller's live sessions, most recently used first: category, method, status, size.

    With API keys on, only the sessions of the caller's key; without keys, every session.
    Listing does not count as use.
    """
    infos = await store.list(principal, limit)
    cache: ChangeCache = request.app.state.summary_cache
    summaries = []
    for info in infos:
        changed = _change(info)
        meta = cache.get(info.session_id, changed)
        if meta is None:  # a session's summary is read once per change, not at every poll
            try:
                raw = await store.peek(info.session_id)
            except SessionNotFound:  # deleted or expired since the listing
                continue
            meta = SessionState.summary(raw)
            cache.put(info.session_id, changed, meta)
        summaries.append(
            SessionSummary(
                session_id=info.session_id,
                created=info.created,
                last_used=info.last_used,
                **meta,
            )
        )
    return SessionList(sessions=summaries, count=await store.count(principal))


@router.get(
    "/v1/sessions/{session_id}/live",
    response_model=LiveView,
    responses={304: {"description": "unchanged since the ETag sent"}, **error_responses(404, 503)},
)
async def live(
    session_id: str,
    request: Request,
    store: StoreDep,
    principal: PrincipalDep,
    map_version: Annotated[
        str | None,
        Query(
            pattern="^[0-9a-f]{0,32}$",
            description="the map.version the caller has: the map image is left out if current",
        ),
    ] = None,
) -> Response:
    """The session as the live view draws it: graph, every direction's score and its terms,
    pose, trail, goals, the planned path, the map. ``If-None-Match`` with the last ``ETag``
    answers 304 until the session changes."""
    info = await check_owner(store, session_id, principal)
    changed = _change(info)
    etag = f'"{changed}-{map_version or ""}"'  # the answer also depends on the map the caller has
    headers = {"ETag": etag, "Cache-Control": "no-cache, private"}
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=304, headers=headers)
    cache: ChangeCache = request.app.state.live_cache
    view = cache.get(session_id, changed)
    if view is None:  # drawn once per change, however often (or tag-less) the polls come
        raw = await store.peek(session_id)
        view = await asyncio.to_thread(_live, raw, session_id)
        cache.put(session_id, changed, view)
    return JSONResponse(_for_caller(view, etag, map_version), headers=headers)


def _change(info: SessionInfo) -> str:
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


def _live(raw: bytes, session_id: str) -> dict:
    view = live_view(SessionState.from_bytes(raw), session_id, version="")
    return LiveView.model_validate(view).model_dump(mode="json")


def _for_caller(view: dict, etag: str, map_version: str | None) -> dict:
    """The drawn view with this answer's tag, less the map image the caller already has."""
    out = {**view, "version": etag}
    if view["map"] is not None and view["map"]["version"] == map_version:
        out["map"] = {**view["map"], "image": None}
    return out


def _page(name: str) -> HTMLResponse:
    return HTMLResponse((PAGES / name).read_text(encoding="utf-8"), headers=PAGE_HEADERS)


@pages.get("/v1/sessions/{session_id}/view", response_class=HTMLResponse)
async def session_page(session_id: str) -> HTMLResponse:
    """The live view of one session: an HTML page that polls ``/live`` and draws it.

    Open with ``#key=<API key>`` after the address when keys are on (or type it in the page);
    ``#follow`` moves on to the newest session when this one ends.
    """
    return _page("session.html")


@pages.get(INDEX_URL, response_class=HTMLResponse)
async def index_page() -> HTMLResponse:
    """An HTML page listing the caller's sessions, each linked to its live view."""
    return _page("index.html")


def install_view(app: FastAPI) -> None:
    """Serve the pages, their script and their style sheet, all open (no key: they hold no
    data). The data routes (``router``) are included with the other /v1 routes."""
    app.include_router(pages)
    app.state.live_cache = ChangeCache(64)  # whole views, maps and paths included
    app.state.summary_cache = ChangeCache(4096)  # a few small fields each
    app.mount(ASSETS_URL, StaticFiles(directory=str(PAGES)), name="view-assets")
