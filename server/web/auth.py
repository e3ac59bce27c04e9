"""The server's one credential: a token in ``?token=`` (browsers cannot set headers on a WebSocket) or
``Authorization: Bearer``, compared in constant time."""

from __future__ import annotations

import hmac
from urllib.parse import urlsplit

from aiohttp import web


def authorized(request: web.Request, token: str | None) -> bool:
    """Whether ``request`` carries ``token`` (always, when the server has none)."""
    if token is None:
        return True
    given = request.query.get("token")
    header = request.headers.get("Authorization", "")
    if given is None and header.lower().startswith("bearer "):
        given = header[7:].strip()
    if given is None:
        return False
    # headers that are not UTF-8 reach here as surrogate escapes: compare their bytes, never fail on them
    return hmac.compare_digest(given.encode("utf-8", "surrogateescape"), token.encode())


def unauthorized() -> web.HTTPUnauthorized:
    """The 401 answer, saying how to give the token."""
    return web.HTTPUnauthorized(
        text="unauthorized: this server needs its token (?token=TOKEN or Authorization: Bearer TOKEN)\n",
        headers={"WWW-Authenticate": 'Bearer realm="vvcast"'},
    )


def origin_allowed(request: web.Request, allowed: tuple[str, ...]) -> bool:
    """Whether a WebSocket upgrade may come from the request's ``Origin``: none (a non-browser client: a headset
    app, ``vvcast replay``), the server's own origin (same host and port as the request's ``Host``), or one of
    ``allowed`` (``scheme://host[:port]``). Browsers always send it, so a page elsewhere cannot drive this server."""
    origin = request.headers.get("Origin")
    if origin is None:
        return True
    origin = origin.strip().rstrip("/").lower()
    if origin in (a.rstrip("/").lower() for a in allowed):
        return True
    try:
        parts = urlsplit(origin)
        host = request.host.lower()
    except ValueError:
        return False
    return parts.scheme in ("http", "https") and parts.netloc == host


def forbidden_origin(origin: str) -> web.HTTPForbidden:
    shown = origin.encode("ascii", "backslashreplace").decode()[:200]
    return web.HTTPForbidden(
        text=f"forbidden: origin {shown!r} may not open a session here (same origin or --allowed-origins only)\n"
    )
