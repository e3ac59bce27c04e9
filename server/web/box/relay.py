"""One session's WebSocket carried between its client and its worker, both ways, message for message: the front's
server socket on one side, an aiohttp client socket to the worker on the other. Whichever side closes first, the
other is closed with the same code and reason; a worker that vanishes (it died) closes its clients with 1012
"service restart", so they reconnect as after a restart (to another worker, or to this one started again)."""

from __future__ import annotations

import asyncio
import contextlib
import logging

import aiohttp
from aiohttp import WSCloseCode, WSMsgType, web

LOG = logging.getLogger("vvcast.box")
WORKER_GONE = (WSCloseCode.SERVICE_RESTART, b"worker restart: reconnect")


Socket = web.WebSocketResponse | aiohttp.ClientWebSocketResponse


async def _pump(source: Socket, sink: Socket) -> tuple[int, bytes] | None:
    """Pass ``source``'s messages to ``sink`` until ``source`` closes: its close frame's (code, reason), or None
    when it ended without one (the peer vanished)."""
    while True:
        msg = await source.receive()
        if msg.type == WSMsgType.TEXT:
            await sink.send_str(msg.data)
        elif msg.type == WSMsgType.BINARY:
            await sink.send_bytes(msg.data)
        elif msg.type == WSMsgType.CLOSE:
            reason = msg.extra or ""
            return int(msg.data), reason.encode() if isinstance(reason, str) else bytes(reason)
        elif msg.type in (WSMsgType.CLOSING, WSMsgType.CLOSED, WSMsgType.ERROR):
            code = source.close_code
            if code is None or code in (WSCloseCode.ABNORMAL_CLOSURE, 1005):
                return None
            return code, b""


async def relay(client: web.WebSocketResponse, worker: aiohttp.ClientWebSocketResponse, name: str) -> None:
    """Carry messages both ways until one side closes; then close the other with its code and reason."""
    up = asyncio.create_task(_pump(client, worker), name=f"{name} relay up")
    down = asyncio.create_task(_pump(worker, client), name=f"{name} relay down")
    try:
        done, _ = await asyncio.wait((up, down), return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in (up, down):
            if not task.done():
                task.cancel()
        await asyncio.gather(up, down, return_exceptions=True)
    ended = down if down in done else up
    how = None if ended.cancelled() or ended.exception() is not None else ended.result()
    if ended is down and how is None and client.closed:  # the client went while a message was passed to it
        ended = up
    if ended is down:
        if how is None:
            LOG.warning("%s: the worker's socket ended without a close frame: the client is asked to reconnect", name)
        code, reason = how or WORKER_GONE
        with contextlib.suppress(Exception):
            await client.close(code=code, message=reason)
        with contextlib.suppress(Exception):
            await worker.close()
    else:
        code, reason = how or (WSCloseCode.GOING_AWAY, b"client gone")
        with contextlib.suppress(Exception):
            await worker.close(code=code, message=reason)
        with contextlib.suppress(Exception):
            await client.close()
