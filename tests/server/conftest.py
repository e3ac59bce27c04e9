"""Fixtures for the server tests: a real vvcast app on a real 127.0.0.1 port."""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator, Callable
from typing import Any

import pytest
from aiohttp import web

from server.app import STATE, configure_process, create_app
from server.config import ServerConfig


@contextlib.asynccontextmanager
async def running_server(
    config: ServerConfig | None = None, **app_kwargs: Any
) -> AsyncIterator[tuple[str, Any]]:
    """Serve ``config`` on 127.0.0.1 (a free port); yields (base URL, the app's state)."""
    config = (config or ServerConfig()).replace(host="127.0.0.1", port=0)
    configure_process(config, hardware=False)
    app = create_app(config, **app_kwargs)
    runner = web.AppRunner(app, access_log=None)
    await runner.setup()
    site = web.TCPSite(runner, "127.0.0.1", 0)
    await site.start()
    port = runner.addresses[0][1]
    try:
        yield f"http://127.0.0.1:{port}", app[STATE]
    finally:
        await runner.cleanup()


@pytest.fixture
def server_factory() -> Callable[..., Any]:
    return running_server
