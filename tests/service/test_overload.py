"""Admission control at the API: a full model queue is 503 OVERLOADED with Retry-After, a
request's X-Request-Timeout deadline is 503 DEADLINE_EXCEEDED, and the client retries a 503
that says when to."""

from __future__ import annotations

import asyncio
import time

import httpx
import numpy as np
import pytest

from client import ApiError as ClientApiError
from client import Client, encode_image, retry_wait
from service.api.waiting import Deadline, while_wanted
from service.app import create_app
from service.config import Settings
from service.errors import RouteError
from tests.service.inprocess import ReadyClient

IMAGES = [encode_image(np.full((32, 32, 3), i * 20, np.uint8)) for i in range(12)]


def app_with(**kw) -> ReadyClient:
    settings = Settings(untrained=True, untrained_input_size=32, torch_threads=1, **kw)
    return ReadyClient(create_app(settings))


def test_a_request_larger_than_the_queue_is_overloaded() -> None:
    with app_with(max_queued_images=8) as c:
        r = c.post("/v1/value", json={"images": IMAGES})
        assert r.status_code == 503 and r.json()["error"]["code"] == "OVERLOADED"
        assert int(r.headers["retry-after"]) >= 1
        assert c.post("/v1/value", json={"images": IMAGES[:8]}).status_code == 200


@pytest.mark.parametrize("value", ["0", "-1", "abc", "1e9", "nan"])
def test_a_bad_timeout_header_is_422(value: str) -> None:
    with app_with() as c:
        r = c.post("/v1/value", json={"images": IMAGES[:1]}, headers={"X-Request-Timeout": value})
        assert r.status_code == 422 and r.json()["error"]["code"] == "INVALID_TIMEOUT"


def test_a_deadline_the_queue_cannot_meet_is_refused_at_admission() -> None:
    with app_with() as c:
        r = c.post("/v1/value", json={"images": IMAGES}, headers={"X-Request-Timeout": "1e-6"})
        assert r.status_code == 503 and r.json()["error"]["code"] == "OVERLOADED"
        assert "retry-after" in r.headers
        r = c.post("/v1/value", json={"images": IMAGES}, headers={"X-Request-Timeout": "60"})
        assert r.status_code == 200 and len(r.json()["values"]) == 12


class StaysConnected:
    """A request whose client never leaves: receive() waits forever."""

    async def receive(self) -> dict:
        await asyncio.Event().wait()
        return {"type": "http.disconnect"}


class LeavesAfter(StaysConnected):
    def __init__(self, seconds: float) -> None:
        self.seconds = seconds

    async def receive(self) -> dict:
        await asyncio.sleep(self.seconds)
        return {"type": "http.disconnect"}


def test_work_past_its_deadline_or_its_client_is_cancelled() -> None:
    async def body(request, budget_s: float | None) -> tuple[str, bool]:
        cancelled = asyncio.Event()

        async def work() -> None:
            try:
                await asyncio.sleep(30)
            except asyncio.CancelledError:
                cancelled.set()
                raise

        deadline = None if budget_s is None else Deadline(budget_s, time.monotonic() + budget_s)
        with pytest.raises(RouteError) as err:
            await while_wanted(request, work(), deadline)
        return err.value.code, cancelled.is_set()

    assert asyncio.run(body(StaysConnected(), 0.05)) == ("DEADLINE_EXCEEDED", True)
    assert asyncio.run(body(LeavesAfter(0.05), None)) == ("CLIENT_GONE", True)


def test_the_client_retries_a_503_with_retry_after_a_bounded_number_of_times() -> None:
    calls: list[int] = []

    def handler(request: httpx.Request) -> httpx.Response:
        calls.append(1)
        if len(calls) <= 2:
            error = {"code": "OVERLOADED", "message": "full", "details": None}
            return httpx.Response(503, json={"error": error}, headers={"Retry-After": "0"})
        return httpx.Response(200, json={"status": "ok"})

    with Client("http://test", transport=httpx.MockTransport(handler)) as c:
        assert c.health() and len(calls) == 3
    calls.clear()
    with Client("http://test", transport=httpx.MockTransport(handler), retries=1) as c:
        with pytest.raises(ClientApiError) as err:
            c.health()
        assert err.value.code == "OVERLOADED" and len(calls) == 2


def test_the_retry_wait_follows_retry_after_with_jitter_and_gives_up() -> None:
    busy = httpx.Response(503, text="busy", headers={"Retry-After": "2"})
    assert all(2.0 <= retry_wait(busy, 0, 3) <= 3.0 for _ in range(50))
    assert retry_wait(busy, 3, 3) is None  # out of attempts
    assert retry_wait(httpx.Response(503, text="busy"), 0, 3) is None  # no Retry-After
    assert retry_wait(httpx.Response(500, headers={"Retry-After": "1"}), 0, 3) is None
