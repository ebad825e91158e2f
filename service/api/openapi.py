"""The OpenAPI document, completed with every error each operation can answer.

FastAPI documents a route's 2xx response and the ``responses=`` it is told about; the errors
that middleware and dependencies add on the way (the 413 of the body limit, 422 validation of any
parameter, 401 of the API keys, 503 of an unreachable session store) would otherwise be missing,
and its default 422 schema (``HTTPValidationError``) is not the envelope this server sends. The
document is what clients generate code from and what the schemathesis fuzz test checks every
response against, so it must list exactly what the server does.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

ENVELOPE_REF = "#/components/schemas/ErrorResponse"
_FASTAPI_422 = "#/components/schemas/HTTPValidationError"

#: Why each status is added, in the words the document shows.
_WHY = {
    401: "Missing or wrong API key (error envelope)",
    413: "Request body, image or grid over the server's limits (error envelope)",
    422: "Invalid request (error envelope)",
    503: "The session store is unreachable (error envelope)",
}


def install_openapi(app: FastAPI) -> None:
    """Replace ``app.openapi`` with a builder that documents every error with the envelope."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = get_openapi(
                title=app.title,
                version=app.version,
                summary=app.summary,
                description=app.description,
                routes=app.routes,
            )
            complete_error_responses(schema)
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]


def complete_error_responses(schema: dict[str, Any]) -> None:
    """Add the errors each operation can give and point every error at the envelope (in place).

    - any request body: 413 (the body limit applies to every route) and 422;
    - any parameter: 422;
    - an operation under ``security``: 401;
    - a session operation (``/v1/sessions...``): 503 when the session store is unreachable.
    """
    for path, operations in schema.get("paths", {}).items():
        for operation in operations.values():
            if not isinstance(operation, dict) or "responses" not in operation:
                continue
            responses: dict[str, Any] = operation["responses"]
            wanted: set[int] = set()
            if "requestBody" in operation:
                wanted |= {413, 422}
            if operation.get("parameters"):
                wanted.add(422)
            if operation.get("security"):
                wanted.add(401)
            if path.startswith("/v1/sessions"):
                wanted.add(503)
            for status in sorted(wanted):
                responses.setdefault(str(status), _envelope(_WHY[status]))
            for status, response in responses.items():
                if status[:1] in "45":
                    _point_at_envelope(response)
    _drop_unreferenced(schema, ("HTTPValidationError", "ValidationError"))


def _envelope(description: str) -> dict[str, Any]:
    return {
        "description": description,
        "content": {"application/json": {"schema": {"$ref": ENVELOPE_REF}}},
    }


def _point_at_envelope(response: dict[str, Any]) -> None:
    content = response.setdefault("content", {})
    media = content.setdefault("application/json", {})
    schema = media.get("schema")
    if schema is None or schema.get("$ref") == _FASTAPI_422:
        media["schema"] = {"$ref": ENVELOPE_REF}


def _drop_unreferenced(schema: dict[str, Any], names: tuple[str, ...]) -> None:
    components = schema.get("components", {}).get("schemas", {})
    for name in names:
        if name in components and not _references(schema, f"#/components/schemas/{name}", name):
            del components[name]


def _references(node: Any, ref: str, skip: str, key: str | None = None) -> bool:
    """Whether ``ref`` occurs anywhere in ``node`` outside the component named ``skip``."""
    if isinstance(node, dict):
        if node.get("$ref") == ref:
            return True
        return any(_references(v, ref, skip, k) for k, v in node.items() if k != skip)
    if isinstance(node, list):
        return any(_references(v, ref, skip) for v in node)
    return False
