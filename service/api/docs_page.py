"""The API's documentation page, ``/docs``, served without a request leaving the server.

FastAPI's own page loads Swagger UI's JavaScript and CSS from a CDN, so on a robot's offline
network it is blank. Here the assets are Swagger UI 5's release files (Apache-2.0) as the
``fastapi-offline`` package ships them (MIT; only its static files are used), served under
``/docs/assets/``. Swagger UI 5 reads OpenAPI 3.1, the version FastAPI writes (Swagger UI 4
draws nothing for it). The page and its assets are open like ``/openapi.json``: no API key.
"""

from __future__ import annotations

from pathlib import Path

import fastapi_offline
from fastapi import FastAPI
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse
from starlette.staticfiles import StaticFiles

DOCS_URL = "/docs"
ASSETS_URL = "/docs/assets"
#: Swagger UI 5's swagger-ui-bundle.js, swagger-ui.css and favicon.png.
ASSETS_DIR = Path(fastapi_offline.__file__).resolve().parent / "static"


def install_docs(app: FastAPI) -> None:
    """Serve Swagger UI at DOCS_URL from local assets (the app is made with docs_url=None)."""
    app.mount(ASSETS_URL, StaticFiles(directory=str(ASSETS_DIR)), name="docs-assets")

    @app.get(DOCS_URL, include_in_schema=False)
    async def docs() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=app.openapi_url or "/openapi.json",
            title=f"{app.title}: the HTTP API",
            swagger_js_url=f"{ASSETS_URL}/swagger-ui-bundle.js",
            swagger_css_url=f"{ASSETS_URL}/swagger-ui.css",
            swagger_favicon_url=f"{ASSETS_URL}/favicon.png",
            # The validator badge would ask validator.swagger.io about the document.
            swagger_ui_parameters={"validatorUrl": None},
        )
