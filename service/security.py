"""API keys: optional bearer tokens, and the principal (session owner) each one stands for.

Choices, in one place:

- Keys come from ``VLV_API_KEYS`` (comma-separated) and ``VLV_API_KEYS_FILE`` (one per line,
  ``#`` starts a comment, blank lines ignored); both add up and duplicates collapse. No key at
  all means auth is off and every route is open, as before keys existed. A key file that yields
  no key, or a key that could not travel in an ``Authorization`` header (whitespace, non-ASCII),
  is a startup error: a typo must not silently open the server.
- With keys on, ``service.middleware.ApiKeyAuth`` answers every request outside the open
  paths (:func:`is_open_path`) without ``Authorization: Bearer <known key>`` with 401
  ``UNAUTHORIZED`` and ``WWW-Authenticate: Bearer``, before routing, before the body is read
  and before any session lookup, so an unauthenticated request learns nothing (not even whether
  a path or a session exists, nor whether its body was valid). Missing, malformed and wrong
  keys get the same bytes. Open: liveness, readiness, metrics, the API documents and the live
  view's pages (which hold no data: their script sends the key); keep ``/metrics`` off the
  public network if route counts are sensitive.
- A key is never stored or logged as such: the server keeps SHA-256 digests, compares the
  digest of the presented token with every one of them (``hmac.compare_digest``, no early exit,
  so timing says nothing about which key or how much of it matched), and names the caller by
  the :func:`principal_id` of its key (16 hex digits of the digest): that id is the sessions'
  owner, in the store and in logs.
- :data:`BEARER` is FastAPI's ``HTTPBearer(auto_error=False)``: as a router dependency (only
  while keys are on, so the document never claims auth the server does not ask for) it puts the
  bearer scheme into /openapi.json and the /docs "Authorize" button; it enforces nothing itself.
"""

from __future__ import annotations

import hashlib
import hmac
import re
from collections.abc import Iterable
from pathlib import Path

from fastapi import Request
from fastapi.security import HTTPBearer

from service.config import Settings

#: Paths that never need a key: probes, metrics, the OpenAPI document and its viewers.
OPEN_PATHS = frozenset({"/healthz", "/readyz", "/metrics", "/openapi.json", "/docs"})

#: The headers of every response, whatever route or mount serves it (``RequestContext`` sets
#: them): a page loads only what this server serves, runs no inline script, reaches no other
#: host and cannot be framed; no type is sniffed; no address leaks in a Referer.
SECURITY_HEADERS = {
    "Content-Security-Policy": "default-src 'none'; script-src 'self'; style-src 'self'; "
    "img-src 'self' data:; connect-src 'self'; base-uri 'none'; form-action 'none'; "
    "frame-ancestors 'none'",
    "X-Frame-Options": "DENY",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
}

#: Where the middleware leaves the caller's principal (``request.state.principal``).
PRINCIPAL_KEY = "principal"

UNAUTHORIZED_MESSAGE = "missing or invalid API key: send 'Authorization: Bearer <key>'"

BEARER = HTTPBearer(
    auto_error=False,
    scheme_name="ApiKey",
    description="An API key of the server (VLV_API_KEYS), as 'Authorization: Bearer <key>'.",
)

_KEY_CHARS = re.compile(r"[\x21-\x7e]+")  # visible ASCII: what a header value can carry as is


class ApiKeyError(ValueError):
    """The configured keys are unusable (an empty key file, a key with whitespace...)."""


def principal_id(key: str) -> str:
    """The non-secret name of a key: the first 16 hex digits of its SHA-256."""
    return _digest(key).hex()[:16]


def _digest(key: str) -> bytes:
    return hashlib.sha256(key.encode()).digest()


def load_api_keys(settings: Settings) -> list[str]:
    """The keys of ``api_keys`` and ``api_keys_file``, in order, without duplicates.

    Raises :class:`ApiKeyError` for a missing or unreadable file, a file with no key, or a key
    that is not visible ASCII.
    """
    keys: list[tuple[str, str]] = []  # (key, where it came from)
    if settings.api_keys:
        keys += [(k.strip(), "VLV_API_KEYS") for k in settings.api_keys.split(",")]
        keys = [(k, where) for k, where in keys if k]
    if settings.api_keys_file is not None:
        path = Path(settings.api_keys_file)
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            raise ApiKeyError(f"VLV_API_KEYS_FILE {str(path)!r} cannot be read: {exc}") from exc
        from_file = [
            (line.strip(), f"{path}:{n}")
            for n, line in enumerate(lines, 1)
            if line.strip() and not line.strip().startswith("#")
        ]
        if not from_file:
            raise ApiKeyError(
                f"VLV_API_KEYS_FILE {str(path)!r} holds no key (one per line; # comments); "
                "unset it to run without API keys"
            )
        keys += from_file
    for key, where in keys:
        if not _KEY_CHARS.fullmatch(key):
            raise ApiKeyError(
                f"API key from {where} has whitespace or non-ASCII characters; it could not be "
                "sent as 'Authorization: Bearer <key>'"
            )
    return list(dict.fromkeys(k for k, _ in keys))


class KeyRing:
    """The server's keys as digests; empty means auth is off."""

    def __init__(self, keys: Iterable[str] = ()) -> None:
        self._digests = [_digest(k) for k in dict.fromkeys(keys)]

    @classmethod
    def from_settings(cls, settings: Settings) -> KeyRing:
        """The keys :func:`load_api_keys` finds (raises :class:`ApiKeyError` as it does)."""
        return cls(load_api_keys(settings))

    @property
    def enabled(self) -> bool:
        return bool(self._digests)

    def __len__(self) -> int:
        return len(self._digests)

    def principal(self, authorization: str | None) -> str | None:
        """The principal of an ``Authorization`` header value, or None if it names no key."""
        token = bearer_token(authorization)
        if token is None:
            return None
        digest = _digest(token)
        found: bytes | None = None
        for known in self._digests:  # all of them, match or not: constant work per request
            if hmac.compare_digest(digest, known):
                found = known
        return found.hex()[:16] if found is not None else None


def bearer_token(authorization: str | None) -> str | None:
    """The token of ``Bearer <token>`` (scheme case-insensitive), or None for anything else."""
    if not authorization:
        return None
    scheme, _, token = authorization.strip().partition(" ")
    token = token.strip()
    if scheme.lower() != "bearer" or not token or not _KEY_CHARS.fullmatch(token):
        return None
    return token


#: Served without a key too: the documentation page's and the live view's own assets.
OPEN_PREFIXES = ("/docs/assets/", "/v1/view/assets/")

#: The live view's pages: the same page for every session id, holding no session data; its
#: script sends the key with the requests that read a session.
OPEN_PATTERNS = (re.compile(r"/v1/sessions/[^/]+/view"), re.compile(r"/v1/view"))


def is_open_path(path: str) -> bool:
    """Whether ``path`` is served without a key (OPEN_PATHS, OPEN_PREFIXES, OPEN_PATTERNS)."""
    return (
        path in OPEN_PATHS
        or path.startswith(OPEN_PREFIXES)
        or any(p.fullmatch(path) for p in OPEN_PATTERNS)
    )


def get_principal(request: Request) -> str | None:
    """Route dependency: the caller's principal (None without keys), as ApiKeyAuth found it."""
    state = request.scope.get("state") or {}
    if PRINCIPAL_KEY not in state:
        # Fail closed: a route reached without the middleware must not act as "no owner".
        raise RuntimeError("ApiKeyAuth middleware is not installed")
    return state[PRINCIPAL_KEY]
