"""``vvcast replay``'s live status line: elapsed time, frames shown per second and the server's M2P, redrawn in place
on stderr while the replay runs (only on a terminal and without ``--quiet``: a log or a pipe gets nothing); and the
run around it, where Ctrl-C keeps what was measured so far."""

from __future__ import annotations

import asyncio
import contextlib
import signal
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TextIO


@dataclass(frozen=True)
class LiveStatus:
    """A replay's state now (``ReplaySession.live()``); times on the client clock, ms."""

    now_ms: float
    start_ms: float | None  # when the first pose is measured; None before the session is up
    shown: int  # frames shown so far
    m2p_p50_ms: float | None  # the server's median M2P from its last stats (None before the first)
    reconnects: int
    connected: bool


def format_status(now: LiveStatus, fps: float | None, duration_s: float | None) -> str:
    """One line: ``replay 12.0/30 s  29.8 fps  M2P 44 ms  1 reconnect``."""
    if now.start_ms is None:
        return "replay: connecting..."
    elapsed_s = max(0.0, (now.now_ms - now.start_ms) / 1000.0)
    parts = [f"replay {elapsed_s:.1f}" + (f"/{duration_s:.0f} s" if duration_s else " s")]
    parts.append("-- fps" if fps is None else f"{fps:.1f} fps")
    parts.append("M2P --" if now.m2p_p50_ms is None else f"M2P {now.m2p_p50_ms:.0f} ms")
    if now.reconnects:
        parts.append(f"{now.reconnects} reconnect{'s' if now.reconnects > 1 else ''}")
    if not now.connected:
        parts.append("(no session)")
    return "  ".join(parts)


class StatusLine:
    """Redraws ``format_status`` every ``period_s`` on ``stream`` while running; ``stop()`` clears the line."""

    def __init__(
        self,
        live: Callable[[], LiveStatus],
        duration_s: float | None,
        stream: TextIO | None = None,
        period_s: float = 0.5,
    ) -> None:
        self._live, self._duration_s, self._period_s = live, duration_s, period_s
        self._stream = stream or sys.stderr
        self._task: asyncio.Task[None] | None = None
        self._width = 0

    def start(self) -> None:
        self._task = asyncio.ensure_future(self._loop())

    async def _loop(self) -> None:
        last: LiveStatus | None = None
        while True:
            now = self._live()
            fps = None
            if last is not None and last.start_ms is not None and now.now_ms > last.now_ms:
                fps = (now.shown - last.shown) * 1000.0 / (now.now_ms - last.now_ms)
            self._draw(format_status(now, fps, self._duration_s))
            if last is None or now.now_ms - last.now_ms >= 1000.0:  # fps over about a second
                last = now
            await asyncio.sleep(self._period_s)

    def _draw(self, text: str) -> None:
        self._stream.write("\r" + text.ljust(self._width))
        self._stream.flush()
        self._width = len(text)

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        if self._width:
            self._stream.write("\r" + " " * self._width + "\r")
            self._stream.flush()


async def run_interactive(session: Any, status: bool, duration_s: float | None) -> Any:
    """``vvcast replay``'s run of a ReplaySession: the status line when ``status``; the first Ctrl-C stops it with
    what was measured so far (a second one, or one while it is still connecting, ends it at once: KeyboardInterrupt,
    nothing written)."""
    loop = asyncio.get_running_loop()
    task = asyncio.ensure_future(session.run())

    def interrupted() -> None:
        loop.remove_signal_handler(signal.SIGINT)
        if session.live().start_ms is None:  # nothing measured yet: do not wait out the connect timeout
            task.cancel()
        else:
            session.stop("interrupted (Ctrl-C)")

    loop.add_signal_handler(signal.SIGINT, interrupted)
    line = StatusLine(session.live, duration_s) if status else None
    if line is not None:
        line.start()
    try:
        return await task
    except asyncio.CancelledError:
        raise KeyboardInterrupt from None
    finally:
        loop.remove_signal_handler(signal.SIGINT)
        if line is not None:
            await line.stop()
