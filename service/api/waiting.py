"""Waiting for model work on behalf of a client that may go away or set a deadline.

``X-Request-Timeout: <seconds>`` (0 < s <= 600) sets a request's deadline, counted from its
arrival (its head read): work still queued or running then is dropped and the answer is 503
``DEADLINE_EXCEEDED``. A client that disconnects
has its queued work dropped too (its images leave the batcher's queue unrun), so abandoned
requests do not keep the model busy after their clients stop. A request whose deadline the
queue ahead of it already exceeds is refused at once (503 OVERLOADED with Retry-After).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import Awaitable
from dataclasses import dataclass
from typing import TypeVar

from fastapi import Request

from service.errors import RouteError
from service.middleware import ARRIVED_KEY

T = TypeVar("T")
TIMEOUT_HEADER = "x-request-timeout"
MAX_TIMEOUT_S = 600.0


@dataclass(frozen=True)
class Deadline:
    """A request's deadline: the budget its client gave, and when it ends (monotonic)."""

    budget_s: float
    at: float

    def left_s(self) -> float:
        return max(0.0, self.at - time.monotonic())


def request_deadline(request: Request) -> Deadline | None:
    """The request's ``X-Request-Timeout`` deadline, or None; 422 for a value that is not one."""
    raw = request.headers.get(TIMEOUT_HEADER)
    if raw is None:
        return None
    try:
        seconds = float(raw)
    except ValueError:
        seconds = math.nan
    if not (0 < seconds <= MAX_TIMEOUT_S):
        raise RouteError(
            422,
            "INVALID_TIMEOUT",
            f"X-Request-Timeout must be seconds in (0, {MAX_TIMEOUT_S:g}], got {raw!r}",
        )
    arrived = request.scope.get("state", {}).get(ARRIVED_KEY, time.monotonic())
    return Deadline(seconds, arrived + seconds)


async def _disconnected(request: Request) -> None:
    """Returns when the client has gone (the body is read already: only disconnects come)."""
    while (await request.receive())["type"] != "http.disconnect":
        pass


async def while_wanted(request: Request, work: Awaitable[T], deadline: Deadline | None) -> T:
    """work's result, unless the deadline (request_deadline's) passes (503), or the client
    leaves (work cancelled)."""
    task = asyncio.ensure_future(work)
    gone = asyncio.ensure_future(_disconnected(request))
    timeout = None if deadline is None else deadline.left_s()
    try:
        done, _ = await asyncio.wait({task, gone}, timeout=timeout, return_when="FIRST_COMPLETED")
    finally:
        gone.cancel()
        if not task.done():
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
    if task in done:
        return task.result()
    if gone in done or deadline is None:
        raise RouteError(499, "CLIENT_GONE", "the client closed the connection")  # never seen
    raise RouteError(
        503,
        "DEADLINE_EXCEEDED",
        f"the request's deadline of {deadline.budget_s:g} s passed before the model answered",
        {"timeout_s": deadline.budget_s},
    )
