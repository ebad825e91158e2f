"""Sync and async HTTP clients over httpx; both share the request builders, the parsers and
what happens around each exchange (:mod:`client._transport`).

Every call either returns its answer or raises a :class:`~client.errors.ClientError`: an
``ApiError`` when the server answered with an error, a ``TransportError`` when no answer came.
"""

from __future__ import annotations

import asyncio
import os
import time
from collections.abc import Sequence
from typing import Any, Union

import httpx
import numpy as np

from client._models import (
    ModelInfo,
    NextGoal,
    PlanResult,
    ValueResult,
    model_info_from,
    next_goal_from,
    plan_result_from,
    value_result_from,
)
from client._transport import (
    DEFAULT_RETRIES,
    Attempts,
    checked_deadline,
    json_answer,
    transport_error,
)
from client.detections import Detection
from client.errors import ApiError, TransportError
from client.grid import OccupancyGrid
from client.wire import b64encode, encode_grid, encode_image

#: An image as the caller has it: RGB uint8 (H, W, 3), PNG/JPEG file bytes, or base64 text.
ImageLike = Union[np.ndarray, bytes, str]
#: A start as (x, y) or (x, y, heading_rad).
StartLike = Sequence[float]

DEFAULT_TIMEOUT = httpx.Timeout(30.0, connect=5.0)


def _image_b64(image: ImageLike, fmt: str) -> str:
    if isinstance(image, str):
        return image
    if isinstance(image, (bytes, bytearray)):
        return b64encode(bytes(image))
    return encode_image(np.asarray(image), fmt)


def _value_body(images: Sequence[ImageLike], fmt: str) -> dict[str, Any]:
    return {"images": [_image_b64(im, fmt) for im in images]}


def _plan_body(
    grid: OccupancyGrid | dict[str, Any],
    start: StartLike,
    goal: Sequence[float] | None,
    goals: Sequence[Sequence[float]] | None,
    agent_radius_m: float,
    goal_tolerance_m: float,
    unknown: str,
    grid_encoding: str,
) -> dict[str, Any]:
    if (goal is None) == (goals is None):
        raise ValueError("give exactly one of goal or goals")
    start = [float(v) for v in start]
    if len(start) not in (2, 3):
        raise ValueError("start must be (x, y) or (x, y, heading_rad)")
    body: dict[str, Any] = {
        "map": grid if isinstance(grid, dict) else encode_grid(grid, grid_encoding),
        "start": dict(zip(("x", "y", "heading_rad"), start)),
        "agent_radius_m": agent_radius_m,
        "goal_tolerance_m": goal_tolerance_m,
        "unknown": unknown,
    }
    if goal is not None:
        body["goal_xy"] = [float(v) for v in goal]
    else:
        body["goals_xy"] = [[float(v) for v in g] for g in goals or []]
    return body


def _session_body(category: str, options: dict[str, Any]) -> dict[str, Any]:
    return {"category": category, **{k: v for k, v in options.items() if v is not None}}


def _next_goal_body(
    pose: Sequence[float],
    images: Sequence[ImageLike] | None,
    values: Sequence[float] | None,
    detections: Sequence[Sequence[Detection | dict[str, Any]]] | None,
    grid: OccupancyGrid | dict[str, Any] | None,
    feedback: str | None,
    image_format: str,
    grid_encoding: str,
) -> dict[str, Any]:
    if images is not None and values is not None:
        raise ValueError("give the panorama as images or as values, not both")
    x, y, heading = (float(v) for v in pose)
    body: dict[str, Any] = {"pose": {"x": x, "y": y, "heading_rad": heading}}
    if images is not None:
        body["panorama"] = {"images": [_image_b64(im, image_format) for im in images]}
    elif values is not None:
        body["panorama"] = {"values": [float(v) for v in values]}
    if detections is not None:
        body["detections"] = [
            [d.to_dict() if isinstance(d, Detection) else dict(d) for d in image]
            for image in detections
        ]
    if grid is not None:
        body["map"] = grid if isinstance(grid, dict) else encode_grid(grid, grid_encoding)
    if feedback is not None:
        body["feedback"] = feedback
    return body


def _url(base_url: httpx.URL, path: str) -> str:
    """base_url and path, as httpx joins them for the calls (under base_url's own path)."""
    return f"{str(base_url).rstrip('/')}{path}"


def _view_url(base_url: httpx.URL, session_id: str) -> str:
    return _url(base_url, f"/v1/sessions/{session_id}/view")


def _attempts(client: Client | AsyncClient, deadline_s: float | None, timeout: Any) -> Attempts:
    """A call's attempts: its own deadline, else the client's."""
    deadline = checked_deadline(deadline_s) if deadline_s is not None else client.deadline_s
    return Attempts(client.retries, deadline, timeout)


def _check(response: httpx.Response) -> Any:
    """A 2xx answer's JSON; ApiError for any other answer."""
    if response.is_success:
        return json_answer(response)
    try:
        body = response.json()
    except ValueError:
        body = None
    raise ApiError.from_response(response.status_code, body, response.text)


def _png(response: httpx.Response) -> bytes:
    """An image answer's bytes (an error answer raises ApiError, as _check does)."""
    if not response.is_success:
        _check(response)
    return response.content


#: The environment variable a client takes its API key from when none is passed.
API_KEY_ENV = "VLV_API_KEY"


def _auth(api_key: str | None) -> dict[str, str]:
    """The Authorization header for ``api_key``, else for ``$VLV_API_KEY``; none without either."""
    key = api_key if api_key is not None else os.environ.get(API_KEY_ENV)
    return {"Authorization": f"Bearer {key}"} if key else {}


class Client:
    """Blocking client. ``Client("http://127.0.0.1:8000")``; use as a context manager.

    ``api_key`` is the bearer token of a server that has API keys on (default: the
    ``VLV_API_KEY`` environment variable, so the sim runner and its workers pick it up).
    ``retries``: how often a 503 with Retry-After (the server overloaded, its session store
    away) is tried again, after the time it asks for plus jitter. ``deadline_s``: every call's
    deadline, retries included (``X-Request-Timeout``; ``value``, ``plan`` and ``next_goal``
    take their own); None, the default, gives calls none beyond ``timeout``.

    A call that gets no answer raises ``TransportError``; one answered with an error,
    ``ApiError``; both are ``ClientError`` (docs/client.md says which to catch).
    """

    def __init__(
        self,
        base_url: str,
        *,
        timeout: httpx.Timeout | float = DEFAULT_TIMEOUT,
        image_format: str = "png",
        grid_encoding: str = "png",
        transport: httpx.BaseTransport | None = None,
        api_key: str | None = None,
        retries: int = DEFAULT_RETRIES,
        deadline_s: float | None = None,
    ) -> None:
        self.image_format = image_format
        self.grid_encoding = grid_encoding
        self.retries = retries
        self.deadline_s = checked_deadline(deadline_s)
        self._http = httpx.Client(
            base_url=base_url, timeout=timeout, transport=transport, headers=_auth(api_key)
        )

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def _exchange(
        self, method: str, path: str, body: Any = None, deadline_s: float | None = None
    ) -> httpx.Response:
        """The answer to the request, after the retries that 503s ask for; TransportError
        when none comes."""
        attempts = _attempts(self, deadline_s, self._http.timeout)
        while True:
            try:
                response = self._http.request(method, path, json=body, **attempts.options())
            except httpx.HTTPError as exc:
                raise transport_error(exc, method, _url(self._http.base_url, path)) from exc
            wait = attempts.wait_before_retry(response)
            if wait is None:
                return response
            time.sleep(wait)

    def _get(self, path: str) -> Any:
        return _check(self._exchange("GET", path))

    def _post(self, path: str, body: dict[str, Any], deadline_s: float | None = None) -> Any:
        return _check(self._exchange("POST", path, body, deadline_s))

    def health(self) -> bool:
        """True when /healthz answers 200."""
        return self._get("/healthz")["status"] == "ok"

    def ready(self) -> bool:
        """True once the server is ready (/readyz 200); False while it answers 503 (loading)
        or cannot be reached (TransportError): poll it while the robot boots."""
        try:
            self._get("/readyz")
        except TransportError:
            return False
        except ApiError as exc:
            if exc.status == 503:
                return False
            raise
        return True

    def model(self) -> ModelInfo:
        """GET /v1/model."""
        return model_info_from(self._get("/v1/model"))

    def value(self, images: Sequence[ImageLike], *, deadline_s: float | None = None) -> ValueResult:
        """POST /v1/value: per-class values of each image, in order."""
        body = _value_body(images, self.image_format)
        return value_result_from(self._post("/v1/value", body, deadline_s))

    def plan(
        self,
        grid: OccupancyGrid | dict[str, Any],
        start: StartLike,
        goal: Sequence[float] | None = None,
        *,
        goals: Sequence[Sequence[float]] | None = None,
        agent_radius_m: float = 0.1,
        goal_tolerance_m: float = 0.25,
        unknown: str = "free",
        deadline_s: float | None = None,
    ) -> PlanResult:
        """POST /v1/plan from start (x, y[, heading_rad]) to a goal or the nearest of goals."""
        body = _plan_body(
            grid, start, goal, goals, agent_radius_m, goal_tolerance_m, unknown, self.grid_encoding
        )
        return plan_result_from(self._post("/v1/plan", body, deadline_s))

    def create_session(self, category: str, **options: Any) -> str:
        """POST /v1/sessions; options as docs/http-api.md lists them (method, lambdas,
        stop_distance_m, seed, ...)."""
        return self._post("/v1/sessions", _session_body(category, options))["session_id"]

    def next_goal(
        self,
        session_id: str,
        pose: Sequence[float],
        *,
        images: Sequence[ImageLike] | None = None,
        values: Sequence[float] | None = None,
        detections: Sequence[Sequence[Detection | dict[str, Any]]] | None = None,
        grid: OccupancyGrid | dict[str, Any] | None = None,
        feedback: str | None = None,
        deadline_s: float | None = None,
    ) -> NextGoal:
        """POST /v1/sessions/{id}/next_goal with the pose (x, y, heading_rad) and what is new."""
        body = _next_goal_body(
            pose, images, values, detections, grid, feedback, self.image_format, self.grid_encoding
        )
        return next_goal_from(self._post(f"/v1/sessions/{session_id}/next_goal", body, deadline_s))

    def session(self, session_id: str) -> dict[str, Any]:
        """GET /v1/sessions/{id}: nodes, scores, heap size, status."""
        return self._get(f"/v1/sessions/{session_id}")

    def session_map_png(self, session_id: str) -> bytes:
        """GET /v1/sessions/{id}/map.png: the picture of the graph on the map."""
        return _png(self._exchange("GET", f"/v1/sessions/{session_id}/map.png"))

    def delete_session(self, session_id: str) -> None:
        """DELETE /v1/sessions/{id}."""
        _check(self._exchange("DELETE", f"/v1/sessions/{session_id}"))

    def sessions(self, limit: int = 100) -> list[dict[str, Any]]:
        """GET /v1/sessions: this key's live sessions, most recently used first."""
        return self._get(f"/v1/sessions?limit={int(limit)}")["sessions"]

    def live(self, session_id: str) -> dict[str, Any]:
        """GET /v1/sessions/{id}/live: what the live view draws (directions with their terms,
        the planned path, the map image)."""
        return self._get(f"/v1/sessions/{session_id}/live")

    def view_url(self, session_id: str) -> str:
        """The address of the session's live view, for a browser (add ``#key=<key>`` with keys
        on: the fragment never reaches the server)."""
        return _view_url(self._http.base_url, session_id)


class AsyncClient:
    """The same calls as :class:`Client`, awaitable. Use ``async with AsyncClient(url) as c``."""

    def __init__(
        self,
        base_url: str,
        *,
        timeout: httpx.Timeout | float = DEFAULT_TIMEOUT,
        image_format: str = "png",
        grid_encoding: str = "png",
        transport: httpx.AsyncBaseTransport | None = None,
        max_connections: int = 100,
        api_key: str | None = None,
        retries: int = DEFAULT_RETRIES,
        deadline_s: float | None = None,
    ) -> None:
        self.image_format = image_format
        self.grid_encoding = grid_encoding
        self.retries = retries
        self.deadline_s = checked_deadline(deadline_s)
        limits = httpx.Limits(max_connections=max_connections)
        self._http = httpx.AsyncClient(
            base_url=base_url,
            timeout=timeout,
            transport=transport,
            limits=limits,
            headers=_auth(api_key),
        )

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        await self._http.aclose()

    async def _exchange(
        self, method: str, path: str, body: Any = None, deadline_s: float | None = None
    ) -> httpx.Response:
        attempts = _attempts(self, deadline_s, self._http.timeout)
        while True:
            try:
                response = await self._http.request(method, path, json=body, **attempts.options())
            except httpx.HTTPError as exc:
                raise transport_error(exc, method, _url(self._http.base_url, path)) from exc
            wait = attempts.wait_before_retry(response)
            if wait is None:
                return response
            await asyncio.sleep(wait)

    async def _get(self, path: str) -> Any:
        return _check(await self._exchange("GET", path))

    async def _post(self, path: str, body: dict[str, Any], deadline_s: float | None = None) -> Any:
        return _check(await self._exchange("POST", path, body, deadline_s))

    async def health(self) -> bool:
        return (await self._get("/healthz"))["status"] == "ok"

    async def ready(self) -> bool:
        try:
            await self._get("/readyz")
        except TransportError:
            return False
        except ApiError as exc:
            if exc.status == 503:
                return False
            raise
        return True

    async def model(self) -> ModelInfo:
        return model_info_from(await self._get("/v1/model"))

    async def value(
        self, images: Sequence[ImageLike], *, deadline_s: float | None = None
    ) -> ValueResult:
        body = _value_body(images, self.image_format)
        return value_result_from(await self._post("/v1/value", body, deadline_s))

    async def plan(
        self,
        grid: OccupancyGrid | dict[str, Any],
        start: StartLike,
        goal: Sequence[float] | None = None,
        *,
        goals: Sequence[Sequence[float]] | None = None,
        agent_radius_m: float = 0.1,
        goal_tolerance_m: float = 0.25,
        unknown: str = "free",
        deadline_s: float | None = None,
    ) -> PlanResult:
        body = _plan_body(
            grid, start, goal, goals, agent_radius_m, goal_tolerance_m, unknown, self.grid_encoding
        )
        return plan_result_from(await self._post("/v1/plan", body, deadline_s))

    async def create_session(self, category: str, **options: Any) -> str:
        body = _session_body(category, options)
        return (await self._post("/v1/sessions", body))["session_id"]

    async def next_goal(
        self,
        session_id: str,
        pose: Sequence[float],
        *,
        images: Sequence[ImageLike] | None = None,
        values: Sequence[float] | None = None,
        detections: Sequence[Sequence[Detection | dict[str, Any]]] | None = None,
        grid: OccupancyGrid | dict[str, Any] | None = None,
        feedback: str | None = None,
        deadline_s: float | None = None,
    ) -> NextGoal:
        body = _next_goal_body(
            pose, images, values, detections, grid, feedback, self.image_format, self.grid_encoding
        )
        path = f"/v1/sessions/{session_id}/next_goal"
        return next_goal_from(await self._post(path, body, deadline_s))

    async def session(self, session_id: str) -> dict[str, Any]:
        return await self._get(f"/v1/sessions/{session_id}")

    async def session_map_png(self, session_id: str) -> bytes:
        return _png(await self._exchange("GET", f"/v1/sessions/{session_id}/map.png"))

    async def delete_session(self, session_id: str) -> None:
        _check(await self._exchange("DELETE", f"/v1/sessions/{session_id}"))

    async def sessions(self, limit: int = 100) -> list[dict[str, Any]]:
        return (await self._get(f"/v1/sessions?limit={int(limit)}"))["sessions"]

    async def live(self, session_id: str) -> dict[str, Any]:
        return await self._get(f"/v1/sessions/{session_id}/live")

    def view_url(self, session_id: str) -> str:
        return _view_url(self._http.base_url, session_id)
