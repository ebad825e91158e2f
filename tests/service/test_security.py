"""API keys, session ownership, caps, CORS, request ids and metrics, in-process (TestClient)."""

from __future__ import annotations

import asyncio
import re
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from service.app import create_app
from service.config import Settings
from service.security import ApiKeyError, KeyRing, load_api_keys, principal_id

KEYS = ("key-a", "key-b", "key-cap", "key-nodes", "key-metrics")
ORIGIN = "https://robot.example"
POSE = {"x": 0.0, "y": 0.0, "heading_rad": 0.0}
VALUES = {"values": [0.1 * i for i in range(12)]}
HEX32 = re.compile(r"[0-9a-f]{32}")


def settings(**overrides: Any) -> Settings:
    base: dict[str, Any] = {
        "untrained": True,
        "untrained_input_size": 32,
        "torch_threads": 1,
        "api_keys": None,
        "api_keys_file": None,
        "cors_origins": "",
        "max_body_bytes": 4096,
        "max_sessions_per_key": 3,
        "max_nodes_per_session": 2,
    }
    return Settings(**{**base, **overrides})


def auth(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


@pytest.fixture(scope="module")
def keyed_app() -> FastAPI:
    return create_app(settings(api_keys=",".join(KEYS), cors_origins=ORIGIN))


@pytest.fixture(scope="module")
def c(keyed_app: FastAPI) -> Iterator[TestClient]:
    with TestClient(keyed_app) as client:
        yield client


def create(c: TestClient, key: str) -> str:
    r = c.post("/v1/sessions", json={"category": "bed"}, headers=auth(key))
    assert r.status_code == 201, r.text
    return r.json()["session_id"]


def next_goal(c: TestClient, sid: str, key: str, **body: Any) -> Any:
    return c.post(f"/v1/sessions/{sid}/next_goal", json={"pose": POSE, **body}, headers=auth(key))


# --- 401 ---------------------------------------------------------------------------------------

BAD_AUTH = [
    None,
    "Bearer wrong-key",
    "Bearer key-a-but-longer",
    "Bearer",
    "Bearer    ",
    "key-a",
    "Basic a2V5LWE6",
    "Bearer key-a extra",
    "Token key-a",
]


def test_missing_wrong_and_malformed_keys_get_one_identical_401(c: TestClient) -> None:
    sid = create(c, "key-a")
    calls = [
        ("POST", "/v1/sessions", {"category": "bed"}),
        ("POST", "/v1/value", {"images": []}),
        ("POST", "/v1/plan", {}),
        ("GET", "/v1/model", None),
        ("GET", f"/v1/sessions/{sid}", None),  # a real session: still nothing about it
        ("GET", "/v1/sessions/not-a-session", None),
        ("DELETE", f"/v1/sessions/{sid}", None),
        ("GET", "/v1/nowhere", None),  # not even whether a path exists
    ]
    bodies = set()
    for header in BAD_AUTH:
        headers = {} if header is None else {"Authorization": header}
        for method, path, body in calls:
            r = c.request(method, path, json=body, headers=headers)
            assert r.status_code == 401, (header, path, r.text)
            assert r.headers["www-authenticate"] == "Bearer"
            assert r.json()["error"]["code"] == "UNAUTHORIZED"
            bodies.add(r.content)
    assert len(bodies) == 1, bodies
    assert c.get(f"/v1/sessions/{sid}", headers=auth("key-a")).status_code == 200


def test_auth_comes_before_the_body_is_read(c: TestClient) -> None:
    bad_json = c.post("/v1/value", content=b'{"images": [', headers={"content-type": "x"})
    too_big = c.post("/v1/value", content=b"x" * 10_000)
    for r in (bad_json, too_big):
        assert r.status_code == 401 and r.json()["error"]["code"] == "UNAUTHORIZED"


def test_a_right_key_works_and_the_scheme_is_case_insensitive(c: TestClient) -> None:
    for header in ("Bearer key-b", "bearer key-b", "BEARER  key-b "):
        r = c.post("/v1/sessions", json={"category": "chair"}, headers={"Authorization": header})
        assert r.status_code == 201, (header, r.text)
        sid = r.json()["session_id"]
        assert c.delete(f"/v1/sessions/{sid}", headers=auth("key-b")).status_code == 204


def test_probes_metrics_and_docs_stay_open(c: TestClient) -> None:
    assert c.get("/healthz").status_code == 200
    # Without a key /readyz answers as the probe (never 401): NOT_READY while the model loads
    # in the background, then 200 "ready" (polled, with a deadline).
    deadline = time.monotonic() + 60
    while (r := c.get("/readyz")).status_code == 503 and time.monotonic() < deadline:
        assert r.json()["error"]["code"] == "NOT_READY", r.text
        time.sleep(0.05)
    assert (r.status_code, r.json()) == (200, {"status": "ready"}), r.text
    assert c.get("/metrics").status_code == 200
    assert c.get("/openapi.json").status_code == 200
    assert c.get("/docs").status_code == 200


def test_openapi_declares_the_bearer_scheme_only_while_keys_are_on(c: TestClient) -> None:
    doc = c.get("/openapi.json").json()
    schemes = doc["components"]["securitySchemes"]
    assert [s["scheme"] for s in schemes.values()] == ["bearer"]
    create_op = doc["paths"]["/v1/sessions"]["post"]
    assert create_op["security"] and "401" in create_op["responses"]
    assert "429" in create_op["responses"]
    assert "security" not in doc["paths"]["/healthz"]["get"]
    with TestClient(create_app(settings())) as open_client:
        open_doc = open_client.get("/openapi.json").json()
    assert "securitySchemes" not in open_doc.get("components", {})
    assert "security" not in open_doc["paths"]["/v1/sessions"]["post"]


# --- ownership -------------------------------------------------------------------------------


def test_another_key_gets_404_for_every_session_route_and_changes_nothing(c: TestClient) -> None:
    sid = create(c, "key-a")
    assert next_goal(c, sid, "key-a", panorama=VALUES).status_code == 200
    before = c.get(f"/v1/sessions/{sid}", headers=auth("key-a")).json()
    unknown = c.get("/v1/sessions/AAAAAAAAAAAAAAAAAAAAAA", headers=auth("key-b"))
    assert unknown.status_code == 404
    attempts = [
        c.get(f"/v1/sessions/{sid}", headers=auth("key-b")),
        next_goal(c, sid, "key-b", panorama=VALUES),
        next_goal(c, sid, "key-b", feedback="infeasible"),
        c.get(f"/v1/sessions/{sid}/map.png", headers=auth("key-b")),
        c.delete(f"/v1/sessions/{sid}", headers=auth("key-b")),
    ]
    for r in attempts:
        assert r.status_code == 404, r.text
        assert r.content == unknown.content  # indistinguishable from an id that never existed
    after = c.get(f"/v1/sessions/{sid}", headers=auth("key-a")).json()
    assert after == before
    assert c.get(f"/v1/sessions/{sid}/map.png", headers=auth("key-a")).status_code == 200
    assert next_goal(c, sid, "key-a", feedback="infeasible").status_code == 200
    assert c.delete(f"/v1/sessions/{sid}", headers=auth("key-a")).status_code == 204


def test_the_owner_is_the_keys_id_never_the_key(keyed_app: FastAPI, c: TestClient) -> None:
    sid = create(c, "key-a")
    info = asyncio.run(keyed_app.state.vlv.sessions.info(sid))
    assert info.owner == principal_id("key-a")
    assert re.fullmatch(r"[0-9a-f]{16}", info.owner) and "key-a" not in info.owner
    c.delete(f"/v1/sessions/{sid}", headers=auth("key-a"))


def test_without_keys_everything_is_open_and_unowned() -> None:
    app = create_app(settings(max_sessions_per_key=2))
    with TestClient(app) as client:
        # No per-key cap without keys (max_sessions with LRU eviction bounds the store).
        ids = [client.post("/v1/sessions", json={"category": "bed"}) for _ in range(4)]
        assert [r.status_code for r in ids] == [201] * 4
        sid = ids[0].json()["session_id"]
        r = client.post(f"/v1/sessions/{sid}/next_goal", json={"pose": POSE, "panorama": VALUES})
        assert r.status_code == 200
        assert client.get(f"/v1/sessions/{sid}", headers=auth("anything")).status_code == 200
        assert asyncio.run(app.state.vlv.sessions.info(sid)).owner is None


# --- caps ------------------------------------------------------------------------------------


def test_session_cap_per_key_is_429_and_a_delete_frees_a_slot(c: TestClient) -> None:
    ids = [create(c, "key-cap") for _ in range(3)]
    r = c.post("/v1/sessions", json={"category": "bed"}, headers=auth("key-cap"))
    assert r.status_code == 429
    err = r.json()["error"]
    assert err["code"] == "SESSION_LIMIT" and err["details"] == {"limit": 3}
    other = create(c, "key-b")  # the cap is per key
    assert c.delete(f"/v1/sessions/{ids[0]}", headers=auth("key-cap")).status_code == 204
    ids[0] = create(c, "key-cap")
    for sid in ids:
        assert c.delete(f"/v1/sessions/{sid}", headers=auth("key-cap")).status_code == 204
    c.delete(f"/v1/sessions/{other}", headers=auth("key-b"))


def test_node_cap_is_409_and_leaves_the_session_unchanged(c: TestClient) -> None:
    sid = create(c, "key-nodes")
    for _ in range(2):  # max_nodes_per_session = 2
        assert next_goal(c, sid, "key-nodes", panorama=VALUES).status_code == 200
    before = c.get(f"/v1/sessions/{sid}", headers=auth("key-nodes")).json()
    assert len(before["nodes"]) == 2
    r = next_goal(c, sid, "key-nodes", panorama=VALUES, feedback="reached")
    assert r.status_code == 409
    err = r.json()["error"]
    assert err["code"] == "NODE_LIMIT" and err["details"] == {"nodes": 2, "max_nodes": 2}
    assert c.get(f"/v1/sessions/{sid}", headers=auth("key-nodes")).json() == before
    # Calls that add no node still work.
    assert next_goal(c, sid, "key-nodes", feedback="infeasible").status_code == 200
    c.delete(f"/v1/sessions/{sid}", headers=auth("key-nodes"))


# --- CORS ------------------------------------------------------------------------------------


def preflight(client: TestClient, origin: str) -> Any:
    return client.options(
        "/v1/sessions",
        headers={
            "Origin": origin,
            "Access-Control-Request-Method": "POST",
            "Access-Control-Request-Headers": "authorization, content-type, x-request-id",
        },
    )


def test_cors_preflight_allows_the_configured_origin_only(c: TestClient) -> None:
    ok = preflight(c, ORIGIN)
    assert ok.status_code == 200
    assert ok.headers["access-control-allow-origin"] == ORIGIN
    allowed = ok.headers["access-control-allow-headers"].lower()
    assert "authorization" in allowed and "x-request-id" in allowed
    denied = preflight(c, "https://evil.example")
    assert denied.status_code == 400
    assert "access-control-allow-origin" not in denied.headers
    # A real cross-origin call (a 401 here) carries the CORS headers, and exposes the request id.
    r = c.get("/v1/model", headers={"Origin": ORIGIN})
    assert r.status_code == 401
    assert r.headers["access-control-allow-origin"] == ORIGIN
    assert r.headers["access-control-expose-headers"].lower() == "x-request-id"


def test_no_cors_headers_without_configured_origins() -> None:
    with TestClient(create_app(settings())) as client:
        r = preflight(client, ORIGIN)
        assert "access-control-allow-origin" not in r.headers
        r = client.get("/healthz", headers={"Origin": ORIGIN})
        assert "access-control-allow-origin" not in r.headers


def test_cors_star_allows_any_origin() -> None:
    with TestClient(create_app(settings(cors_origins="*"))) as client:
        r = preflight(client, "https://anywhere.example")
        assert r.status_code == 200 and r.headers["access-control-allow-origin"] == "*"


# --- request ids -----------------------------------------------------------------------------


def test_a_sane_client_request_id_is_echoed_and_others_replaced(c: TestClient) -> None:
    given = "robot-7.step_0042"
    assert c.get("/healthz", headers={"X-Request-ID": given}).headers["x-request-id"] == given
    assert HEX32.fullmatch(c.get("/healthz").headers["x-request-id"])
    for bad in ("a" * 129, "has space", "semi;colon", "", "ünï"):
        got = c.get("/healthz", headers={"X-Request-ID": bad.encode()}).headers["x-request-id"]
        assert HEX32.fullmatch(got), (bad, got)
    ids = {c.get("/healthz").headers["x-request-id"] for _ in range(5)}
    assert len(ids) == 5


def test_the_request_id_is_on_error_responses_too(c: TestClient) -> None:
    rid = {"X-Request-ID": "err-1"}
    responses = {
        401: c.get("/v1/model", headers=rid),
        404: c.get("/v1/sessions/nope", headers={**rid, **auth("key-a")}),
        413: c.post("/v1/value", content=b"x" * 5000, headers={**rid, **auth("key-a")}),
        422: c.post("/v1/sessions", json={"category": "sofa"}, headers={**rid, **auth("key-a")}),
    }

    def chunks() -> Iterator[bytes]:
        yield b'{"images": ["'
        for _ in range(4):
            yield b"A" * 2048
        yield b'"]}'

    streamed = c.post(
        "/v1/value",
        content=chunks(),
        headers={**rid, **auth("key-a"), "content-type": "application/json"},
    )
    for status, r in [*responses.items(), (413, streamed)]:
        assert r.status_code == status, r.text
        assert r.headers["x-request-id"] == "err-1"
        assert r.json()["error"]["code"]


def test_an_unexpected_500_gets_the_envelope_and_the_request_id() -> None:
    app = create_app(settings())

    @app.get("/boom")
    async def boom() -> None:
        raise RuntimeError("kaput")

    with TestClient(app, raise_server_exceptions=False) as client:
        r = client.get("/boom", headers={"X-Request-ID": "boom-1"})
    assert r.status_code == 500
    assert r.json()["error"]["code"] == "INTERNAL"
    assert r.headers["x-request-id"] == "boom-1"


# --- metrics ---------------------------------------------------------------------------------


def test_metrics_count_open_sessions_and_label_routes_by_template(
    keyed_app: FastAPI, c: TestClient
) -> None:
    ids = [create(c, "key-metrics") for _ in range(2)]
    c.get(f"/v1/sessions/{ids[0]}", headers=auth("key-metrics"))
    c.get("/v1/sessions/made-up-id", headers=auth("key-metrics"))
    text = c.get("/metrics").text
    live = asyncio.run(keyed_app.state.vlv.sessions.count())
    assert f"vlv_sessions_open {float(live)}" in text
    route = 'route="/v1/sessions/{session_id}"'
    assert f'vlv_http_request_duration_seconds_bucket{{le="0.005",{route}}}' in text
    assert 'vlv_http_request_duration_seconds_count{route="/v1/sessions"}' in text
    for sid in ids:
        assert sid not in text  # bounded cardinality: never a raw path
    assert "made-up-id" not in text
    for name in ("vlv_batch_size", "vlv_batch_queue_depth", "vlv_http_requests_total"):
        assert name in text
    for sid in ids:
        c.delete(f"/v1/sessions/{sid}", headers=auth("key-metrics"))
    assert "vlv_sessions_open" in c.get("/metrics").text


# --- key loading -----------------------------------------------------------------------------


def test_keys_come_from_the_list_and_the_file(tmp_path: Path) -> None:
    path = tmp_path / "keys.txt"
    path.write_text("# fleet keys\n\n  file-key-1  \nfile-key-2 \n# old: file-key-0\nalpha\n")
    keys = load_api_keys(settings(api_keys=" alpha, ,beta,", api_keys_file=path))
    assert keys == ["alpha", "beta", "file-key-1", "file-key-2"]
    ring = KeyRing(keys)
    assert ring.enabled and len(ring) == 4
    assert ring.principal("Bearer file-key-2") == principal_id("file-key-2")
    assert ring.principal("Bearer file-key-0") is None
    assert not KeyRing(load_api_keys(settings(api_keys=" , "))).enabled


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "holds no key"),
        ("# only a comment\n\n   \n", "holds no key"),
        ("good-key\nbad key\n", "whitespace"),
    ],
)
def test_an_unusable_key_file_is_refused_at_startup(
    tmp_path: Path, text: str, message: str
) -> None:
    path = tmp_path / "keys.txt"
    path.write_text(text)
    with pytest.raises(ApiKeyError, match=message):
        create_app(settings(api_keys_file=path))


def test_a_missing_key_file_is_refused_at_startup(tmp_path: Path) -> None:
    with pytest.raises(ApiKeyError, match="cannot be read"):
        create_app(settings(api_keys_file=tmp_path / "absent.txt"))


def test_caps_that_overbook_the_store_are_warned_about(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level("WARNING", logger="service")
    create_app(Settings(api_keys="k1,k2", max_sessions=10, max_sessions_per_key=8))
    assert any("exceeds VLV_MAX_SESSIONS=10" in r.getMessage() for r in caplog.records)
    caplog.clear()
    create_app(Settings(api_keys="k1,k2", max_sessions=16, max_sessions_per_key=8))
    assert not any("VLV_MAX_SESSIONS" in r.getMessage() for r in caplog.records)
