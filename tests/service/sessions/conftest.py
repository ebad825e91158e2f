"""Store fixtures: the same contract tests run on the in-memory store and on a real Redis."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.service.sessions.stores import Stores


@pytest.fixture(params=["memory", "redis"])
def stores(request: pytest.FixtureRequest) -> Iterator[Stores]:
    """Stores of each kind in turn: the contract tests run once per implementation."""
    url = request.getfixturevalue("redis_url") if request.param == "redis" else None
    made = Stores(request.param, url)
    yield made
    made.cleanup()


@pytest.fixture
def redis_stores(redis_url: str) -> Iterator[Stores]:
    """Redis stores only, for the behaviours specific to a store shared between processes."""
    made = Stores("redis", redis_url)
    yield made
    made.cleanup()
