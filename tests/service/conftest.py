"""The in-process app the bad-input tests share, built as the end-to-end server is."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.service.inprocess import TEST_ENV, ReadyClient, ready_client


@pytest.fixture(scope="session")
def api() -> Iterator[ReadyClient]:
    """One app for the whole session, with the limits of TEST_ENV, ready to answer."""
    with ready_client(TEST_ENV) as client:
        yield client
