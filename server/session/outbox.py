"""A session's outgoing messages: a bounded queue drained by one writer task, so that sending never blocks the
session (a client that stops reading loses messages, counted, instead of stalling the render loop)."""

from __future__ import annotations

import asyncio
import contextlib
from typing import Any, Protocol

OUTGOING_QUEUE = 1000


class Serialisable(Protocol):
    def to_json(self) -> dict[str, Any]: ...


class Outbox:
    """Queues protocol messages for one WebSocket and writes them in order."""

    def __init__(self, ws: Any, size: int = OUTGOING_QUEUE) -> None:
        self._ws = ws
        self._queue: asyncio.Queue[dict[str, Any] | None] = asyncio.Queue(size)
        self._writer = asyncio.ensure_future(self._write_loop())
        self.dropped = 0
        self.closed = False

    def send(self, message: Serialisable) -> None:
        """Queue ``message`` (a protocol message); never blocks."""
        if self.closed:
            return
        try:
            self._queue.put_nowait(message.to_json())
        except asyncio.QueueFull:
            self.dropped += 1

    async def _write_loop(self) -> None:
        while True:
            message = await self._queue.get()
            if message is None:
                return
            try:
                await self._ws.send_json(message)
            except (ConnectionError, RuntimeError):
                return

    async def flush(self, timeout_s: float) -> None:
        """Write what is queued (at most ``timeout_s``), then stop writing."""
        with contextlib.suppress(asyncio.QueueFull):
            self._queue.put_nowait(None)
        with contextlib.suppress(Exception):
            await asyncio.wait_for(asyncio.shield(self._writer), timeout_s)

    async def close(self) -> None:
        """Stop writing; what is still queued is dropped."""
        self.closed = True
        self._writer.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await self._writer
