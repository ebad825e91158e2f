"""A real uvicorn server on 127.0.0.1, started once per test session."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from sim_runner.launcher import ServerProcess, spawn_server

#: Limits the e2e tests probe; small so the oversize cases stay cheap.
TEST_ENV = {
    "VLV_MAX_BODY_BYTES": str(4 * 1024 * 1024),
    "VLV_MAX_GRID_CELLS": str(1000 * 1000),
    "VLV_MAX_IMAGE_SIDE": "1024",
    "VLV_MAX_IMAGES": "64",
    "VLV_MAX_WAIT_MS": "10",
    "VLV_LOG_LEVEL": "warning",
}


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    with spawn_server(tmp_path_factory.mktemp("server"), TEST_ENV) as srv:
        yield srv


@pytest.fixture(scope="session")
def server_env() -> dict[str, str]:
    return dict(TEST_ENV)


@pytest.fixture(scope="session")
def base_url(server: ServerProcess) -> str:
    return server.url
