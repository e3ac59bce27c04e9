"""The web client's files: ``/`` is client_web/index.html, everything else under client_web/ (its node_modules/
included: the client loads its pinned packages from there) is served as static files."""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from aiohttp import web

LOG = logging.getLogger("vvcast.app")
REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_STATIC_DIR = REPO_ROOT / "client_web"


def add_static_routes(app: web.Application, static_dir: Path | None) -> None:
    """Serve ``static_dir`` (None: client_web/ beside the package) at ``/``."""
    static_dir = static_dir or DEFAULT_STATIC_DIR
    app.router.add_get("/", _index_handler(static_dir))
    if static_dir.is_dir():
        app.router.add_static("/", static_dir, show_index=False, follow_symlinks=True)
    else:
        LOG.warning("no web client: %s is not a directory", static_dir)


def _index_handler(static_dir: Path) -> Callable[[web.Request], Any]:
    async def index(request: web.Request) -> web.StreamResponse:
        page = static_dir / "index.html"
        if not page.is_file():
            raise web.HTTPNotFound(text=f"no web client here: {page} is missing\n")
        return web.FileResponse(page)

    return index
