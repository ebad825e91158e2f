"""The live view: a page that shows a session while a robot runs it, and the data it polls.

- ``GET /v1/sessions/{id}/live``: one session as the page draws it (the ``LiveView`` schema),
  with an ``ETag``: a poll that sends it back as ``If-None-Match`` gets ``304`` until the
  session changes. Reading it does not count as use, so a watched session still expires.
- ``GET /v1/sessions/{id}/view`` and ``GET /v1/view``: the pages. They hold no session data
  (the same bytes for any id, so they are served without a key, like ``/docs``); their script
  sends the key, which the page takes from its address's fragment (``#key=...``, which browsers
  never send to the server) or asks for, as an ``Authorization`` header.

The index page lists the caller's sessions with ``GET /v1/sessions`` (a sessions route).
"""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, FastAPI, Query, Request, Response
from fastapi.responses import HTMLResponse, JSONResponse
from starlette.staticfiles import StaticFiles

from service.api.deps import PrincipalDep, StateDep, StoreDep
from service.api.schemas import LiveView
from service.api.session_access import change_token, check_owner
from service.errors import error_responses
from service.live_view import live_view
from service.policy import SessionState
from service.sessions import SessionInfo

router = APIRouter(tags=["view"])
#: The pages: open, so the document gives them no security requirement (see install_view).
pages = APIRouter(tags=["view"])

PAGES = Path(__file__).resolve().parents[1] / "view"
ASSETS_URL = "/v1/view/assets"
INDEX_URL = "/v1/view"

#: The pages' own headers; the security headers (CSP and the rest) are every response's
#: (``service.security.SECURITY_HEADERS``), the static mount's copies of the pages included.
PAGE_HEADERS = {"Cache-Control": "no-cache"}


@router.get(
    "/v1/sessions/{session_id}/live",
    response_model=LiveView,
    responses={
        304: {"description": "unchanged since the ETag sent"},
        **error_responses(404, 409, 503),
    },
)
async def live(
    session_id: str,
    request: Request,
    store: StoreDep,
    principal: PrincipalDep,
    app_state: StateDep,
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
    changed = change_token(info)
    etag = f'"{changed}-{map_version or ""}"'  # the answer also depends on the map the caller has
    headers = {"ETag": etag, "Cache-Control": "no-cache, private"}
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=304, headers=headers)
    cache = app_state.live_views
    view = cache.get(session_id, changed)
    if view is None:  # drawn once per change, however often (or tag-less) the polls come
        raw = await store.peek(session_id)
        view = await asyncio.to_thread(_live, raw, info)
        cache.put(session_id, changed, view)
    return JSONResponse(_for_caller(view, etag, map_version), headers=headers)


def _live(raw: bytes, info: SessionInfo) -> dict:
    state = SessionState.from_bytes(raw)
    view = live_view(state, info.session_id, "", created=info.created, last_used=info.last_used)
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
    app.mount(ASSETS_URL, StaticFiles(directory=str(PAGES)), name="view-assets")
