"""Fuzzing the app with schemathesis, in-process (ASGI), from the app's own OpenAPI document.

Every operation gets a bounded number of generated requests, valid and invalid (schemathesis's
positive and negative modes), derandomised so a CI failure reproduces. Each response must:

- not be a 500 (the HTTP contract: no input, however malformed, yields a 500);
- have a status code, content type, headers and body that the document declares for it;
- be refused (401) when sent again without the key or with a wrong one (``ignored_auth``).

Session operations are fuzzed twice: with generated ids (all unknown: the 404 path) and with the
id of a live session, so the generated bodies reach the policy itself. The app runs with API
keys on (the richer configuration) and the fuzzer sends a valid key. It is the app that
``python -m service`` builds from the same ``VLV_*`` variables (tests.service.inprocess);
tests/e2e/test_bad_input_over_http.py checks that a real server serves the document of the app
built in-process.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractAsyncContextManager

import pytest
import schemathesis
from fastapi import FastAPI
from hypothesis import HealthCheck, settings
from schemathesis.checks import (
    content_type_conformance,
    ignored_auth,
    not_a_server_error,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)
from schemathesis.python.asgi import ASGIClient, shutdown_lifespans

from service.app import create_app
from tests.service.inprocess import settings_from_env

#: Examples per operation (and per session-id variant): bounded, so the file runs in CI.
MAX_EXAMPLES = 40
API_KEY = "fuzz-key-0123456789"
SERVER_ENV = {
    "VLV_API_KEYS": API_KEY,
    "VLV_UNTRAINED": "true",  # a tiny network: the fuzzer is after the API, not the model
    "VLV_UNTRAINED_INPUT_SIZE": "32",
    "VLV_TORCH_THREADS": "1",
    "VLV_LOG_LEVEL": "warning",
    "VLV_MAX_BODY_BYTES": str(1024 * 1024),
    "VLV_MAX_GRID_CELLS": str(200 * 200),
    "VLV_MAX_IMAGE_SIDE": "256",
    "VLV_MAX_NODES_PER_SESSION": "50",
}
CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
    ignored_auth,  # the same request without the key (and with a wrong one) must be a 401
]
AUTH = {"Authorization": f"Bearer {API_KEY}"}


class OneLifespan:
    """The app with one lifespan for the whole module, as a server's process has.

    Schemathesis ends an ASGI app's lifespan after each test and starts it again on the next
    request; the app's own lifespan closes its session store and stops its batcher, so it runs
    once here: the first startup enters it, and only the module's end (``final``) leaves it.
    """

    def __init__(self, app: FastAPI) -> None:
        self.app = app
        self.final = False
        self._running: AbstractAsyncContextManager[None] | None = None

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        if scope["type"] != "lifespan":
            await self.app(scope, receive, send)
            return
        while (await receive())["type"] == "lifespan.startup":
            if self._running is None:
                self._running = self.app.router.lifespan_context(self.app)
                await self._running.__aenter__()
            await send({"type": "lifespan.startup.complete"})
        if self.final and self._running is not None:
            await self._running.__aexit__(None, None, None)
            self._running = None
        await send({"type": "lifespan.shutdown.complete"})


# The app under test, as the server builds it from SERVER_ENV, and its document; schemathesis
# sends the cases to the app itself.
app = OneLifespan(create_app(settings_from_env(SERVER_ENV)))
schema = schemathesis.openapi.from_dict(app.app.openapi())
schema.app = app


@pytest.fixture(scope="module")
def client() -> Iterator[ASGIClient]:
    """A client of the fuzzed app on schemathesis's own ASGI transport, once the model is in
    (as a spawned server is before its tests start); the app's lifespan ends with the module."""
    with ASGIClient(app) as c:
        deadline = time.monotonic() + 60
        while c.get("/readyz").status_code != 200:
            assert time.monotonic() < deadline, "the model did not load"
            time.sleep(0.05)
        yield c
    app.final = True
    with ASGIClient(app):  # started again if schemathesis ended it after the last test
        pass
    shutdown_lifespans()


def test_served_document_is_the_fuzzed_one(client: ASGIClient) -> None:
    served = client.get("/openapi.json", timeout=10).json()
    assert served == schema.raw_schema


class LiveSession:
    """A session id that exists in the app: re-created whenever a fuzzed DELETE removed it."""

    def __init__(self, client: ASGIClient) -> None:
        self.client = client
        self.session_id: str | None = None

    def get(self) -> str:
        if self.session_id is not None:
            r = self.client.get(f"/v1/sessions/{self.session_id}", headers=AUTH, timeout=10)
            if r.status_code == 200:
                return self.session_id
        r = self.client.post("/v1/sessions", json={"category": "chair"}, headers=AUTH)
        assert r.status_code == 201, r.text
        self.session_id = r.json()["session_id"]
        return self.session_id


@pytest.fixture(scope="module")
def live_session(client: ASGIClient) -> LiveSession:
    return LiveSession(client)


@pytest.fixture(scope="module")
def turn() -> Iterator[int]:
    """Alternates session-id cases between generated ids and the live session."""
    return itertools.count()


@schema.parametrize()
@settings(
    max_examples=MAX_EXAMPLES,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=list(HealthCheck),
)
def test_operation(case: schemathesis.Case, live_session: LiveSession, turn: Iterator[int]) -> None:
    if "session_id" in (case.path_parameters or {}) and next(turn) % 2:
        case.path_parameters["session_id"] = live_session.get()
    case.call_and_validate(headers=AUTH, checks=CHECKS, timeout=60)
