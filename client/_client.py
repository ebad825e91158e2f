"""Sync and async HTTP clients over httpx; both share the request builders and parsers."""

from __future__ import annotations

import asyncio
import os
import random
import time
from collections.abc import Sequence
from typing import Any, Union

import httpx
import numpy as np

from client._models import ModelInfo, NextGoal, PlanResult, ValueResult
from client.detections import Detection
from client.errors import ApiError
from client.grid import OccupancyGrid
from client.wire import b64encode, encode_grid, encode_image

#: An image as the caller has it: RGB uint8 (H, W, 3), PNG/JPEG file bytes, or base64 text.
ImageLike = Union[np.ndarray, bytes, str]
#: A start as (x, y) or (x, y, heading_rad).
StartLike = Sequence[float]

DEFAULT_TIMEOUT = httpx.Timeout(30.0, connect=5.0)
#: 503 answers with Retry-After (OVERLOADED, SESSION_STORE_UNAVAILABLE) are retried this many
#: times, after the server's Retry-After (at most MAX_RETRY_WAIT_S) with up to 50% jitter.
DEFAULT_RETRIES = 3
MAX_RETRY_WAIT_S = 10.0


def retry_wait(response: httpx.Response, attempt: int, retries: int) -> float | None:
    """Seconds to wait before retrying a 503 with Retry-After (at most MAX_RETRY_WAIT_S, plus
    up to 50% jitter), or None to give up."""
    after = response.headers.get("retry-after")
    if response.status_code != 503 or after is None or attempt >= retries:
        return None
    try:
        seconds = min(max(float(after), 0.0), MAX_RETRY_WAIT_S)
    except ValueError:
        return None
    return seconds * (1.0 + 0.5 * random.random())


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


def _next_goal(data: dict[str, Any]) -> NextGoal:
    return NextGoal(
        action=data["action"],
        goals_xy=np.asarray(data["goals_xy"], dtype=np.float64).reshape(-1, 2),
        node=int(data["node"]),
        direction=int(data["direction"]),
        score=float(data["score"]),
        status=data["status"],
        heap_size=int(data["heap_size"]),
        nodes=int(data["nodes"]),
        timings_ms=dict(data.get("timings_ms", {})),
    )


def _view_url(base_url: httpx.URL, session_id: str) -> str:
    return f"{str(base_url).rstrip('/')}/v1/sessions/{session_id}/view"  # as the calls, under it


def _check(response: httpx.Response) -> Any:
    if response.is_success:
        return response.json() if response.content else None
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


def _value_result(data: dict[str, Any]) -> ValueResult:
    return ValueResult(
        classes=tuple(data["classes"]),
        values=np.asarray(data["values"], dtype=np.float32).reshape(-1, len(data["classes"])),
        q_values=np.asarray(data["q_values"], dtype=np.float32),
    )


def _plan_result(data: dict[str, Any]) -> PlanResult:
    return PlanResult(
        distance_m=float(data["distance_m"]),
        path_xy=np.asarray(data["path_xy"], dtype=np.float64).reshape(-1, 2),
        next_action=data["next_action"],
        planning_ms=float(data["planning_ms"]),
        goal_index=int(data["goal_index"]),
        reached=bool(data["reached"]),
    )


def _model_info(data: dict[str, Any]) -> ModelInfo:
    return ModelInfo(
        classes=tuple(data["classes"]),
        actions=tuple(data["actions"]),
        input_size=(int(data["input_size"][0]), int(data["input_size"][1])),
        architecture=data["architecture"],
        checkpoint=data["checkpoint"],
        trained=bool(data["trained"]),
        runtime=data["runtime"],
        metadata=dict(data.get("metadata", {})),
        stop_distances={
            m: {c: float(d) for c, d in per.items()}
            for m, per in data.get("stop_distances", {}).items()
        },
        stop_distances_source=str(data.get("stop_distances_source", "defaults")),
        runtime_selection=data.get("runtime_selection"),
    )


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
    away) is tried again, after the time it asks for plus jitter.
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
    ) -> None:
        self.image_format = image_format
        self.grid_encoding = grid_encoding
        self.retries = retries
        self._http = httpx.Client(
            base_url=base_url, timeout=timeout, transport=transport, headers=_auth(api_key)
        )

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def _send(self, method: str, path: str, body: dict[str, Any] | None = None) -> Any:
        for attempt in range(self.retries + 1):
            response = self._http.request(method, path, json=body)
            wait = retry_wait(response, attempt, self.retries)
            if wait is None:
                return _check(response)
            time.sleep(wait)
        raise AssertionError("unreachable")

    def _get(self, path: str) -> Any:
        return self._send("GET", path)

    def _post(self, path: str, body: dict[str, Any]) -> Any:
        return self._send("POST", path, body)

    def health(self) -> bool:
        """True when /healthz answers 200."""
        return self._get("/healthz")["status"] == "ok"

    def ready(self) -> bool:
        """True once the model is loaded (/readyz 200), False on 503."""
        try:
            self._get("/readyz")
        except ApiError as exc:
            if exc.status == 503:
                return False
            raise
        return True

    def model(self) -> ModelInfo:
        """GET /v1/model."""
        return _model_info(self._get("/v1/model"))

    def value(self, images: Sequence[ImageLike]) -> ValueResult:
        """POST /v1/value: per-class values of each image, in order."""
        return _value_result(self._post("/v1/value", _value_body(images, self.image_format)))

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
    ) -> PlanResult:
        """POST /v1/plan from start (x, y[, heading_rad]) to a goal or the nearest of goals."""
        body = _plan_body(
            grid, start, goal, goals, agent_radius_m, goal_tolerance_m, unknown, self.grid_encoding
        )
        return _plan_result(self._post("/v1/plan", body))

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
    ) -> NextGoal:
        """POST /v1/sessions/{id}/next_goal with the pose (x, y, heading_rad) and what is new."""
        body = _next_goal_body(
            pose, images, values, detections, grid, feedback, self.image_format, self.grid_encoding
        )
        return _next_goal(self._post(f"/v1/sessions/{session_id}/next_goal", body))

    def session(self, session_id: str) -> dict[str, Any]:
        """GET /v1/sessions/{id}: nodes, scores, heap size, status."""
        return self._get(f"/v1/sessions/{session_id}")

    def session_map_png(self, session_id: str) -> bytes:
        """GET /v1/sessions/{id}/map.png: the picture of the graph on the map."""
        return _png(self._http.get(f"/v1/sessions/{session_id}/map.png"))

    def delete_session(self, session_id: str) -> None:
        """DELETE /v1/sessions/{id}."""
        _check(self._http.delete(f"/v1/sessions/{session_id}"))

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
    ) -> None:
        self.image_format = image_format
        self.grid_encoding = grid_encoding
        self.retries = retries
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

    async def _send(self, method: str, path: str, body: dict[str, Any] | None = None) -> Any:
        for attempt in range(self.retries + 1):
            response = await self._http.request(method, path, json=body)
            wait = retry_wait(response, attempt, self.retries)
            if wait is None:
                return _check(response)
            await asyncio.sleep(wait)
        raise AssertionError("unreachable")

    async def _get(self, path: str) -> Any:
        return await self._send("GET", path)

    async def _post(self, path: str, body: dict[str, Any]) -> Any:
        return await self._send("POST", path, body)

    async def health(self) -> bool:
        return (await self._get("/healthz"))["status"] == "ok"

    async def ready(self) -> bool:
        try:
            await self._get("/readyz")
        except ApiError as exc:
            if exc.status == 503:
                return False
            raise
        return True

    async def model(self) -> ModelInfo:
        return _model_info(await self._get("/v1/model"))

    async def value(self, images: Sequence[ImageLike]) -> ValueResult:
        return _value_result(await self._post("/v1/value", _value_body(images, self.image_format)))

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
    ) -> PlanResult:
        body = _plan_body(
            grid, start, goal, goals, agent_radius_m, goal_tolerance_m, unknown, self.grid_encoding
        )
        return _plan_result(await self._post("/v1/plan", body))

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
    ) -> NextGoal:
        body = _next_goal_body(
            pose, images, values, detections, grid, feedback, self.image_format, self.grid_encoding
        )
        return _next_goal(await self._post(f"/v1/sessions/{session_id}/next_goal", body))

    async def session(self, session_id: str) -> dict[str, Any]:
        return await self._get(f"/v1/sessions/{session_id}")

    async def session_map_png(self, session_id: str) -> bytes:
        return _png(await self._http.get(f"/v1/sessions/{session_id}/map.png"))

    async def delete_session(self, session_id: str) -> None:
        _check(await self._http.delete(f"/v1/sessions/{session_id}"))

    async def sessions(self, limit: int = 100) -> list[dict[str, Any]]:
        return (await self._get(f"/v1/sessions?limit={int(limit)}"))["sessions"]

    async def live(self, session_id: str) -> dict[str, Any]:
        return await self._get(f"/v1/sessions/{session_id}/live")

    def view_url(self, session_id: str) -> str:
        return _view_url(self._http.base_url, session_id)
