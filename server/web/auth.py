"""The server's one credential: a token in ``?token=`` (browsers cannot set headers on a WebSocket) or
``Authorization: Bearer``, compared in constant time."""

from __future__ import annotations

import hmac

from aiohttp import web


def authorized(request: web.Request, token: str | None) -> bool:
    """Whether ``request`` carries ``token`` (always, when the server has none)."""
    if token is None:
        return True
    given = request.query.get("token")
    header = request.headers.get("Authorization", "")
    if given is None and header.lower().startswith("bearer "):
        given = header[7:].strip()
    return given is not None and hmac.compare_digest(given.encode(), token.encode())


def unauthorized() -> web.HTTPUnauthorized:
    """The 401 answer, saying how to give the token."""
    return web.HTTPUnauthorized(
        text="unauthorized: this server needs its token (?token=TOKEN or Authorization: Bearer TOKEN)\n",
        headers={"WWW-Authenticate": 'Bearer realm="vvcast"'},
    )
