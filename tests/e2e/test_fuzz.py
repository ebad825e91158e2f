"""Fuzzing the real server with schemathesis, from the server's own OpenAPI document.

Every operation gets a bounded number of generated requests, valid and invalid (schemathesis's
positive and negative modes), derandomised so a CI failure reproduces. Each response must:

- not be a 500 (the HTTP contract: no input, however malformed, yields a 500);
- have a status code, content type, headers and body that the document declares for it;
- be refused (401) when sent again without the key or with a wrong one (``ignored_auth``).

Session operations are fuzzed twice: with generated ids (all unknown: the 404 path) and with the
id of a live session, so the generated bodies reach the policy itself. The server runs with API
keys on (the richer configuration) and the fuzzer sends a valid key.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import (
    content_type_conformance,
    ignored_auth,
    not_a_server_error,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from service.app import create_app
from service.config import Settings
from sim_runner.launcher import spawn_server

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

# The document the server serves, built from the same code with the same settings.
schema = schemathesis.openapi.from_dict(create_app(Settings(api_keys=API_KEY)).openapi())


@pytest.fixture(scope="module")
def server_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    with spawn_server(tmp_path_factory.mktemp("fuzz"), SERVER_ENV) as server:
        yield server.url


def test_served_document_is_the_fuzzed_one(server_url: str) -> None:
    served = httpx.get(f"{server_url}/openapi.json", timeout=10).json()
    assert served == schema.raw_schema


class LiveSession:
    """A session id that exists on the server: re-created whenever a fuzzed DELETE removed it."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.session_id: str | None = None

    def get(self) -> str:
        if self.session_id is not None:
            r = httpx.get(f"{self.url}/v1/sessions/{self.session_id}", headers=AUTH, timeout=10)
            if r.status_code == 200:
                return self.session_id
        r = httpx.post(f"{self.url}/v1/sessions", json={"category": "chair"}, headers=AUTH)
        assert r.status_code == 201, r.text
        self.session_id = r.json()["session_id"]
        return self.session_id


@pytest.fixture(scope="module")
def live_session(server_url: str) -> LiveSession:
    return LiveSession(server_url)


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
def test_operation(
    case: schemathesis.Case, server_url: str, live_session: LiveSession, turn: Iterator[int]
) -> None:
    if "session_id" in (case.path_parameters or {}) and next(turn) % 2:
        case.path_parameters["session_id"] = live_session.get()
    case.call_and_validate(base_url=server_url, headers=AUTH, checks=CHECKS, timeout=60)
