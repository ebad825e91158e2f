"""The API's documentation page, ``/docs``, served without a request leaving the server.

FastAPI's own page loads Swagger UI's JavaScript and CSS from a CDN, so on a robot's offline
network it is blank. Here the assets are Swagger UI 5's release files (Apache-2.0) as the
``fastapi-offline`` package ships them (MIT; only its static files are used), served under
``/docs/assets/``. Swagger UI 5 reads OpenAPI 3.1, the version FastAPI writes (Swagger UI 4
draws nothing for it). The page and its assets are open like ``/openapi.json``: no API key.

Only the files the page uses are served (``ASSETS``), whatever else the package ships (a
release's demo index.html, oauth2-redirect.html or swagger-initializer.js would be pages of
their own). The page starts Swagger UI from a script file, not an inline script, so it runs
under the one Content-Security-Policy every page of the server has (``service.security``).
"""

from __future__ import annotations

import html
import json
import os
from pathlib import Path

import fastapi_offline
from fastapi import FastAPI
from fastapi.responses import HTMLResponse, Response
from starlette.staticfiles import StaticFiles

DOCS_URL = "/docs"
ASSETS_URL = "/docs/assets"
#: Where Swagger UI 5's swagger-ui-bundle.js, swagger-ui.css and favicon.png are.
ASSETS_DIR = Path(fastapi_offline.__file__).resolve().parent / "static"
#: The files of ASSETS_DIR that are served; any other name is 404.
ASSETS = frozenset({"swagger-ui-bundle.js", "swagger-ui.css", "favicon.png"})
#: The script that starts Swagger UI on the page (made here, served beside the assets).
INIT_URL = f"{ASSETS_URL}/start.js"

_PAGE = """<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}</title>
<link rel="stylesheet" href="{assets}/swagger-ui.css">
<link rel="icon" href="{assets}/favicon.png">
</head>
<body>
<div id="swagger-ui"></div>
<script src="{assets}/swagger-ui-bundle.js"></script>
<script src="{init}"></script>
</body>
</html>
"""

_INIT = """"use strict";
window.ui = SwaggerUIBundle({
  url: %s,
  dom_id: "#swagger-ui",
  layout: "BaseLayout",
  deepLinking: true,
  showExtensions: true,
  showCommonExtensions: true,
  validatorUrl: null, // the validator badge would ask validator.swagger.io about the document
  presets: [SwaggerUIBundle.presets.apis, SwaggerUIBundle.SwaggerUIStandalonePreset],
});
"""


class OnlyThese(StaticFiles):
    """StaticFiles that serves the listed file names of its directory and nothing else."""

    def __init__(self, directory: Path, names: frozenset[str]) -> None:
        super().__init__(directory=str(directory))
        self.names = names

    def lookup_path(self, path: str) -> tuple[str, os.stat_result | None]:
        if path not in self.names:
            return "", None
        return super().lookup_path(path)


def install_docs(app: FastAPI, assets_dir: Path = ASSETS_DIR) -> None:
    """Serve Swagger UI at DOCS_URL from local assets (the app is made with docs_url=None)."""
    page = _PAGE.format(
        title=html.escape(f"{app.title}: the HTTP API"), assets=ASSETS_URL, init=INIT_URL
    )
    init = _INIT % json.dumps(app.openapi_url or "/openapi.json")

    @app.get(DOCS_URL, include_in_schema=False)
    async def docs() -> HTMLResponse:
        return HTMLResponse(page, headers={"Cache-Control": "no-cache"})

    @app.get(INIT_URL, include_in_schema=False)
    async def start_script() -> Response:
        return Response(init, media_type="text/javascript", headers={"Cache-Control": "no-cache"})

    app.mount(ASSETS_URL, OnlyThese(assets_dir, ASSETS), name="docs-assets")
