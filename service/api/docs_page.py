"""The API's documentation page, ``/docs``, served without a request leaving the server.

FastAPI's own page loads Swagger UI's JavaScript and CSS from a CDN, so on a robot's offline
network it is blank. Here the assets are Swagger UI's release files as the ``swagger-ui-bundle``
package ships them (Apache-2.0, the licence in that package's metadata), served under
``/docs/assets/``. The page and its assets are open like ``/openapi.json``: no API key.
"""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse
from starlette.staticfiles import StaticFiles
from swagger_ui_bundle import swagger_ui_path

DOCS_URL = "/docs"
ASSETS_URL = "/docs/assets"


def install_docs(app: FastAPI) -> None:
    """Serve Swagger UI at DOCS_URL from local assets (the app is made with docs_url=None)."""
    app.mount(ASSETS_URL, StaticFiles(directory=str(swagger_ui_path)), name="docs-assets")

    @app.get(DOCS_URL, include_in_schema=False)
    async def docs() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=app.openapi_url or "/openapi.json",
            title=f"{app.title}: the HTTP API",
            swagger_js_url=f"{ASSETS_URL}/swagger-ui-bundle.js",
            swagger_css_url=f"{ASSETS_URL}/swagger-ui.css",
            swagger_favicon_url=f"{ASSETS_URL}/favicon-32x32.png",
            # The validator badge would ask validator.swagger.io about the document.
            swagger_ui_parameters={"validatorUrl": None},
        )
