"""The web client's files, and nothing else: ``/`` is client_web/index.html; ``/css/``, ``/js/`` and the three
package folders the client loads from node_modules/ (gl-matrix's ES modules, iwer's build, fflate's ES module)
are served as static files, without following symbolic links and without dot files. Every response says
``Referrer-Policy: no-referrer`` (the page's URL may carry the token until the page drops it) and
``X-Content-Type-Options: nosniff``."""

from __future__ import annotations

import logging
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

from aiohttp import web

LOG = logging.getLogger("vvcast.app")
REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_STATIC_DIR = REPO_ROOT / "client_web"
#: URL prefix -> folder under the client's directory: what the page loads (client_web/index.html and its modules)
SERVED_FOLDERS = {
    "/css": "css",
    "/js": "js",
    "/node_modules/gl-matrix/esm": "node_modules/gl-matrix/esm",
    "/node_modules/iwer/build": "node_modules/iwer/build",
    "/node_modules/fflate/esm": "node_modules/fflate/esm",
}
SECURITY_HEADERS = {"Referrer-Policy": "no-referrer", "X-Content-Type-Options": "nosniff"}


def add_static_routes(app: web.Application, static_dir: Path | None) -> None:
    """Serve the client in ``static_dir`` (None: client_web/ beside the package) at ``/``."""
    static_dir = static_dir or DEFAULT_STATIC_DIR
    app.router.add_get("/", _index_handler(static_dir))
    if not static_dir.is_dir():
        LOG.warning("no web client: %s is not a directory", static_dir)
        return
    for prefix, folder in SERVED_FOLDERS.items():
        path = static_dir / folder
        if path.is_dir():
            app.router.add_static(prefix, path, show_index=False, follow_symlinks=False)
        else:
            LOG.warning("web client: %s is missing (run 'npm ci' in %s)", path, static_dir)


@web.middleware
async def security_headers(
    request: web.Request, handler: Callable[[web.Request], Awaitable[web.StreamResponse]]
) -> web.StreamResponse:
    """No dot files anywhere (``/.env``, ``/js/.git/...``: 404), and the security headers on every answer."""
    if any(part.startswith(".") for part in request.path.split("/")):
        raise web.HTTPNotFound(headers=SECURITY_HEADERS)
    try:
        response = await handler(request)
    except web.HTTPException as exc:
        exc.headers.update(SECURITY_HEADERS)
        raise
    if not response.prepared:  # a WebSocket answer went out long ago
        response.headers.update(SECURITY_HEADERS)
    return response


def _index_handler(static_dir: Path) -> Callable[[web.Request], Any]:
    async def index(request: web.Request) -> web.StreamResponse:
        page = static_dir / "index.html"
        if not page.is_file():
            raise web.HTTPNotFound(text=f"no web client here: {page} is missing\n")
        return web.FileResponse(page)

    return index
