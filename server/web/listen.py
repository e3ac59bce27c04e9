"""The server's port opened and said to be: an aiohttp app on ``config.host:config.port`` (with TLS when given),
and the one "listening" line per address that users, tests and the box's front read (docs/server.md)."""

from __future__ import annotations

import ssl

from aiohttp import web

from server.config import ServerConfig


async def listen(
    app: web.Application, config: ServerConfig, ssl_ctx: ssl.SSLContext | None, note: str = ""
) -> web.AppRunner:
    """Serve ``app`` and print ``vvcast serve: listening on URL (WebSocket /ws...)`` for each address (``note``
    added inside the brackets, e.g. the box's worker count); the runner, to clean up."""
    runner = web.AppRunner(app, access_log=None, shutdown_timeout=2.0)
    await runner.setup()
    site = web.TCPSite(runner, config.host, config.port, ssl_context=ssl_ctx)
    await site.start()
    scheme = "https" if ssl_ctx else "http"
    for addr in runner.addresses:
        host, port = addr[0], addr[1]
        shown = f"[{host}]" if ":" in host else host
        print(
            f"vvcast serve: listening on {scheme}://{shown}:{port}/ (WebSocket /ws"
            f"{', token required' if config.token else ''}{note})",
            flush=True,
        )
    return runner
