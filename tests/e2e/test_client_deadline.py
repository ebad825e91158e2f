"""The clients' deadline against a real server: ``deadline_s`` (the client's, or a call's own)
goes out as ``X-Request-Timeout``, and the server holds the request to it."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from client import ApiError, AsyncClient, Client, encode_image

#: Too much work for a hundredth of a second on any CPU; a few seconds without a deadline.
IMAGES = [encode_image(np.full((96, 128, 3), i, np.uint8)) for i in range(32)]
#: What the server answers a request it cannot serve in time: refused at admission, or dropped.
LATE = {"OVERLOADED", "DEADLINE_EXCEEDED"}


def test_a_call_past_its_deadline_is_refused_by_the_server(base_url: str) -> None:
    with Client(base_url) as c:
        assert len(c.value(IMAGES).values) == len(IMAGES)  # no deadline: served
        with pytest.raises(ApiError) as err:
            c.value(IMAGES, deadline_s=0.01)
        assert err.value.status == 503 and err.value.code in LATE
        assert len(c.value(IMAGES, deadline_s=120).values) == len(IMAGES)


def test_the_clients_deadline_applies_to_every_call_unless_one_sets_its_own(base_url: str) -> None:
    with Client(base_url, deadline_s=0.01) as c:
        with pytest.raises(ApiError) as err:
            c.value(IMAGES)
        assert err.value.code in LATE
        assert len(c.value(IMAGES, deadline_s=120).values) == len(IMAGES)
        assert c.ready()  # routes without model work ignore it


def test_the_async_client_sends_its_deadline_too(base_url: str) -> None:
    async def run() -> str:
        async with AsyncClient(base_url, deadline_s=0.01) as c:
            try:
                await c.value(IMAGES)
            except ApiError as exc:
                return exc.code
            return "served"

    assert asyncio.run(run()) in LATE
