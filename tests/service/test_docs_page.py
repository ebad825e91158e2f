"""/docs works on an offline network: the page and everything it loads come from the server."""

from __future__ import annotations

import re

from fastapi.testclient import TestClient

from service.app import create_app
from service.config import Settings


def client(**kw) -> TestClient:
    return TestClient(create_app(Settings(untrained=True, untrained_input_size=32, **kw)))


def references(html: str) -> list[str]:
    return re.findall(r"""(?:src|href|url)\s*[=:]\s*['"]([^'"]+)['"]""", html)


def test_the_docs_page_loads_nothing_from_another_host() -> None:
    with client() as c:
        page = c.get("/docs")
        assert page.status_code == 200 and "text/html" in page.headers["content-type"]
        refs = references(page.text)
        assert {"/docs/assets/swagger-ui-bundle.js", "/docs/assets/swagger-ui.css"} <= set(refs)
        start = c.get("/docs/assets/start.js")  # what starts Swagger UI: a file, not inline
        assert "<script>" not in page.text and "SwaggerUIBundle(" in start.text
        refs += references(start.text)
        assert "/openapi.json" in refs
        assert not re.search(r"https?://", page.text + start.text), "the page names another host"
        for ref in refs:
            asset = c.get(ref)
            assert asset.status_code == 200 and len(asset.content) > 100, ref
        assert (
            c.get("/docs/assets/swagger-ui-bundle.js")
            .headers["content-type"]
            .startswith(("application/javascript", "text/javascript"))
        )
        assert c.get("/redoc").status_code == 404  # ReDoc would load from a CDN


def test_the_docs_page_and_its_assets_need_no_key() -> None:
    with client(api_keys="k1") as c:
        assert c.get("/docs").status_code == 200
        assert c.get("/docs/assets/swagger-ui.css").status_code == 200
        assert c.get("/openapi.json").status_code == 200
        assert c.get("/v1/model").status_code == 401
        # The open prefix is the assets' folder only.
        assert c.get("/docs/other").status_code in (401, 404)
        assert c.get("/docsx").status_code == 401
