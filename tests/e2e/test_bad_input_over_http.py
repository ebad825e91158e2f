"""Malformed requests that depend on the HTTP server itself, against a real uvicorn server: a
body over the limit by its Content-Length and by chunks, and raw bytes that are no JSON.

The schema-level cases run in-process (tests/service/test_bad_input.py, test_hostile.py and
test_fuzz.py) on the app that tests.service.inprocess builds from the same ``VLV_*`` variables;
that this app is the one a real server serves is checked here too.
"""

from __future__ import annotations

import json

import httpx
import pytest

from tests.service.inprocess import settings_from_env
from tests.service.test_bad_input import CASES, assert_refused

#: The in-process cases also sent over the wire: raw bytes, and JSON's non-standard numbers.
OVER_THE_WIRE = ("invalid json", "json not an object", "NaN start", "image too large")


@pytest.mark.parametrize(
    ("route", "body", "status", "code"),
    [c[1:] for c in CASES if c[0] in OVER_THE_WIRE],
    ids=[c[0] for c in CASES if c[0] in OVER_THE_WIRE],
)
def test_raw_bodies_get_the_envelope_over_http(
    base_url: str, route: str, body: object, status: int, code: str
) -> None:
    with httpx.Client(base_url=base_url, timeout=30) as c:
        assert_refused(c, route, body, status, code)


def test_the_server_serves_the_document_of_the_app_built_in_process(
    base_url: str, server_env: dict[str, str]
) -> None:
    from service.app import create_app

    served = httpx.get(base_url + "/openapi.json", timeout=10).json()
    built = create_app(settings_from_env(server_env)).openapi()
    assert served == json.loads(json.dumps(built))


def test_body_over_the_limit_is_413(base_url: str, server_env: dict[str, str]) -> None:
    limit = int(server_env["VLV_MAX_BODY_BYTES"])
    big = {"images": ["A" * (limit + 1024)]}
    r = httpx.post(base_url + "/v1/value", json=big)
    assert r.status_code == 413
    assert r.json()["error"]["code"] == "PAYLOAD_TOO_LARGE"


def test_chunked_body_over_the_limit_is_413(base_url: str, server_env: dict[str, str]) -> None:
    limit = int(server_env["VLV_MAX_BODY_BYTES"])

    def chunks():
        yield b'{"images": ["'
        for _ in range(limit // 65536 + 2):
            yield b"A" * 65536
        yield b'"]}'

    r = httpx.post(
        base_url + "/v1/value", content=chunks(), headers={"content-type": "application/json"}
    )
    assert r.status_code == 413
    assert r.json()["error"]["code"] == "PAYLOAD_TOO_LARGE"
