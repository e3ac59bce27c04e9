"""The session's video track: frames rendered at a steady rate from the newest pose, never a queue of stale
ones.

A producer task renders one frame per tick (``1/fps`` s apart on the server's monotonic clock) by asking the
session (:class:`FrameSource`) for it; the finished frame goes into a one-slot mailbox that aiortc's sender
takes from in :meth:`SteadyRateVideoTrack.recv`. Rendering frame n+1 (render thread) overlaps with encoding
frame n (aiortc's encoder thread). When the encoder is slower, a newer frame replaces the unsent one in the
slot (dropped, ``stale``); when rendering is slower than a tick, missed ticks are skipped and the next frame
is rendered at once from the newest pose (``late``). Presentation timestamps are the tick times (90 kHz
clock). ``phase`` (optional) moves each next tick by what it answers for the tick just rendered and the period
(s; the session's server/session/pose_phase.py, which puts the ticks just after the client's poses arrive)."""

from __future__ import annotations

import asyncio
import contextlib
import fractions
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import av
from aiortc.mediastreams import MediaStreamError, MediaStreamTrack

LOG = logging.getLogger("vvcast.video")
VIDEO_CLOCK_HZ = 90000
VIDEO_TIME_BASE = fractions.Fraction(1, VIDEO_CLOCK_HZ)


@dataclass
class RenderedFrame:
    """One rendered frame on its way to the encoder; what it was rendered for stays with the frame source, under
    its ``number``."""

    number: int
    video: av.VideoFrame
    tick_s: float  # server monotonic time of the frame's tick (s)
    render_s: float  # render + conversion time (s)
    #: what the frame's message still waits for off the render thread (its depth grid): the encoder takes the
    #: frame, and the frame's message goes out, once it is done; None: nothing
    ready: asyncio.Future[None] | None = None


class FrameSource(Protocol):
    async def render_frame(self, number: int, tick_s: float) -> RenderedFrame | None:
        """Render frame ``number`` for the tick at ``tick_s`` from the newest pose (None: nothing to send)."""

    def frame_sent(self, frame: RenderedFrame, encode_s: float | None) -> None:
        """``frame`` goes to the encoder now; ``encode_s``: how long the sender took over the previous one."""

    def frame_dropped(self, frame: RenderedFrame | None, reason: str, count: int = 1) -> None:
        """``reason`` 'stale' (superseded unsent frame) or 'late' (``count`` ticks skipped)."""


class SteadyRateVideoTrack(MediaStreamTrack):
    kind = "video"

    def __init__(
        self,
        source: FrameSource,
        fps: float,
        clock: Callable[[], float] = time.monotonic,
        phase: Callable[[float, float], float] | None = None,
    ) -> None:
        super().__init__()
        if not fps > 0:
            raise ValueError(f"fps must be > 0, got {fps}")
        self._source = source
        self.period_s = 1.0 / fps
        self._clock = clock
        self._phase = phase
        self._slot: RenderedFrame | None = None
        self._ready = asyncio.Event()
        self._producer: asyncio.Task[None] | None = None
        self._start_s: float | None = None
        self._last_handed_s: float | None = None
        self.frames_rendered = 0
        self.frames_sent = 0
        self.frames_stale = 0
        self.ticks_late = 0
        self.error: BaseException | None = None

    def set_fps(self, fps: float) -> None:
        """Tick at ``fps`` from the next tick on (the session's quality controller)."""
        if not fps > 0:
            raise ValueError(f"fps must be > 0, got {fps}")
        self.period_s = 1.0 / fps

    def _ensure_producer(self) -> None:
        if self._producer is None:
            self._start_s = self._clock()
            self._producer = asyncio.ensure_future(self._produce())

    async def _produce(self) -> None:
        assert self._start_s is not None
        next_tick = self._start_s
        number = 0
        try:
            while self.readyState == "live":
                now = self._clock()
                if now < next_tick:
                    await asyncio.sleep(next_tick - now)
                elif now - next_tick >= self.period_s:  # rendering fell behind: skip to the newest tick
                    missed = math.floor((now - next_tick) / self.period_s)
                    next_tick += missed * self.period_s
                    self.ticks_late += missed
                    self._source.frame_dropped(None, "late", missed)
                number += 1
                tick = next_tick
                frame = await self._source.render_frame(number, tick)
                next_tick += self.period_s
                if self._phase is not None:
                    next_tick += self._phase(tick, self.period_s)
                if frame is None:
                    continue
                self.frames_rendered += 1
                if self._slot is not None:
                    self.frames_stale += 1
                    self._source.frame_dropped(self._slot, "stale")
                self._slot = frame
                self._ready.set()
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # a render failure ends the track; the session reports it
            LOG.exception("frame production failed")
            self.error = exc
            self._ready.set()

    async def recv(self) -> av.VideoFrame:
        if self.readyState != "live":
            raise MediaStreamError
        now = self._clock()
        encode_s = None if self._last_handed_s is None else now - self._last_handed_s
        self._ensure_producer()
        while self._slot is None:
            if self.error is not None or self.readyState != "live":
                raise MediaStreamError
            self._ready.clear()
            await self._ready.wait()
        frame, self._slot = self._slot, None
        if frame.ready is not None:
            await asyncio.wait({frame.ready})  # its failure is the frame source's to report
        assert self._start_s is not None
        video = frame.video
        video.pts = int(round((frame.tick_s - self._start_s) * VIDEO_CLOCK_HZ))
        video.time_base = VIDEO_TIME_BASE
        self.frames_sent += 1
        self._source.frame_sent(frame, encode_s)
        self._last_handed_s = self._clock()
        return video

    def stop(self) -> None:
        super().stop()
        if self._producer is not None:
            self._producer.cancel()
        self._ready.set()

    async def wait_stopped(self) -> None:
        """Stop and wait for the producer task to finish."""
        self.stop()
        if self._producer is not None:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._producer
