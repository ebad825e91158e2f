"""The app in this process, as the real server would build it: settings read from ``VLV_*``
variables, a TestClient that waits (bounded) for the model, and the limits the bad-input tests
probe (the end-to-end server runs with the same ones)."""

from __future__ import annotations

import os
import time
from unittest import mock

import httpx
from fastapi.testclient import TestClient

from service.config import Settings

#: Limits the bad-input tests probe; small so the oversize cases stay cheap.
TEST_ENV = {
    "VLV_MAX_BODY_BYTES": str(4 * 1024 * 1024),
    "VLV_MAX_GRID_CELLS": str(1000 * 1000),
    "VLV_MAX_IMAGE_SIDE": "1024",
    "VLV_MAX_IMAGES": "64",
    "VLV_MAX_WAIT_MS": "10",
    "VLV_LOG_LEVEL": "warning",
}


def settings_from_env(env: dict[str, str]) -> Settings:
    """The Settings ``python -m service`` reads with ``env`` added to this process's."""
    with mock.patch.dict(os.environ, env):
        return Settings()


class ReadyClient(TestClient):
    """A TestClient that waits (bounded) for the model to load on entering."""

    def __enter__(self) -> ReadyClient:
        super().__enter__()
        deadline = time.monotonic() + 60
        while self.get("/readyz").status_code != 200:
            assert time.monotonic() < deadline, "the model did not load"
            time.sleep(0.05)
        return self


def ready_client(env: dict[str, str]) -> ReadyClient:
    """A ReadyClient on the app the real server would build with ``env``."""
    from service.app import create_app  # torch and the model's code: only where an app is made

    return ReadyClient(create_app(settings_from_env(env)))


def ready_app(settings: Settings) -> ReadyClient:
    """A ReadyClient on the app of ``settings``, entered (the model has loaded); the caller
    ends it with ``__exit__(None, None, None)``."""
    from service.app import create_app  # torch and the model's code: only where an app is made

    return ReadyClient(create_app(settings)).__enter__()


class AppTransport(httpx.BaseTransport):
    """An httpx transport to an in-process app: the project's Client over a TestClient."""

    def __init__(self, app_client: TestClient) -> None:
        self.app_client = app_client

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        r = self.app_client.request(
            request.method, str(request.url), headers=request.headers, content=request.read()
        )
        return httpx.Response(r.status_code, headers=r.headers, content=r.content)
