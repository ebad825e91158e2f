"""What the server shows to a stranger: no list of sessions without keys unless the operator
asks, one set of security headers on every page whatever route or mount serves it, no unused
Swagger UI page, and a /readyz that names no address."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from service.api.docs_page import ASSETS, install_docs
from service.app import create_app
from service.config import Settings
from service.security import SECURITY_HEADERS
from sim_runner.launcher import free_port

#: Every HTML page the server has, by each route or mount that serves one.
PAGES = (
    "/v1/view",
    "/v1/sessions/some-id/view",
    "/v1/view/assets/index.html",
    "/v1/view/assets/session.html",
    "/docs",
)
#: What Swagger UI releases ship beside the files the page uses.
UNUSED_SWAGGER = ("index.html", "oauth2-redirect.html", "swagger-initializer.js", "index.css")


def client(**kw: object) -> TestClient:
    app = create_app(Settings(untrained=True, untrained_input_size=32, torch_threads=1, **kw))
    return TestClient(app, raise_server_exceptions=False)


def test_without_keys_the_list_is_off_unless_the_operator_turns_it_on() -> None:
    with client() as c:
        sid = c.post("/v1/sessions", json={"category": "bed"}).json()["session_id"]
        r = c.get("/v1/sessions")
        assert r.status_code == 403 and sid not in r.text
        error = r.json()["error"]
        assert error["code"] == "LISTING_DISABLED"
        assert "VLV_LIST_SESSIONS_WITHOUT_KEYS" in error["message"]
        assert c.get(f"/v1/sessions/{sid}").status_code == 200  # the id still opens it
    with client(list_sessions_without_keys=True) as c:
        sid = c.post("/v1/sessions", json={"category": "bed"}).json()["session_id"]
        listed = c.get("/v1/sessions").json()
        assert [s["session_id"] for s in listed["sessions"]] == [sid]
    # With keys on, a key lists its own sessions whatever the setting says.
    with client(api_keys="k1") as c:
        h = {"Authorization": "Bearer k1"}
        sid = c.post("/v1/sessions", json={"category": "bed"}, headers=h).json()["session_id"]
        assert [s["session_id"] for s in c.get("/v1/sessions", headers=h).json()["sessions"]] == [
            sid
        ]


@pytest.mark.parametrize("keys", [None, "k1"])
def test_every_page_has_the_same_security_headers_whatever_serves_it(keys: str | None) -> None:
    with client(api_keys=keys) as c:
        for path in PAGES:
            r = c.get(path)
            assert r.status_code == 200 and r.headers["content-type"].startswith("text/html"), path
            for name, value in SECURITY_HEADERS.items():
                assert r.headers.get(name) == value, (path, name)
        csp = SECURITY_HEADERS["Content-Security-Policy"]
        assert "frame-ancestors 'none'" in csp and "'unsafe-inline'" not in csp
        # The rest carries them too: scripts, the document, errors.
        for path in ("/v1/view/assets/session.js", "/openapi.json", "/v1/nothing", "/healthz"):
            assert c.get(path).headers.get("X-Content-Type-Options") == "nosniff", path


def test_only_the_swagger_ui_files_the_page_uses_are_served(tmp_path: Path) -> None:
    with client() as c:
        for name in UNUSED_SWAGGER:
            assert c.get(f"/docs/assets/{name}").status_code == 404, name
        for name in ASSETS:
            assert c.get(f"/docs/assets/{name}").status_code == 200, name
    # Whatever the package ships: a folder holding a release's demo files serves none of them.
    for name in (*UNUSED_SWAGGER, *ASSETS):
        (tmp_path / name).write_text("petstore.swagger.io" if name in UNUSED_SWAGGER else "x")
    app = FastAPI(docs_url=None, redoc_url=None)
    install_docs(app, tmp_path)
    with TestClient(app) as c:
        for name in UNUSED_SWAGGER:
            r = c.get(f"/docs/assets/{name}")
            assert r.status_code == 404 and "petstore" not in r.text, name
        assert c.get("/docs/assets/swagger-ui.css").status_code == 200


def test_readyz_names_no_address_when_the_store_is_down() -> None:
    port = free_port()
    with client(session_store=f"redis://127.0.0.1:{port}/0") as c:
        for _ in range(600):  # the model loads first (untrained: a moment)
            r = c.get("/readyz")
            if "session store" in r.text:
                break
        assert r.status_code == 503
        assert r.json()["error"] == {
            "code": "NOT_READY",
            "message": "session store unavailable",
            "details": None,
        }
        assert "127.0.0.1" not in r.text and str(port) not in r.text
