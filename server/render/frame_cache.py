"""Decoded frames of one volumetric video, kept once per server and shared by every session that plays it.

A volumetric video loops (the demo: 60 frames, 2 s), so without a cache each session's decode thread decodes the
same frames again every loop: Draco meshes and the texture video, 3.4 ms a frame for the demo, on the cores that
render and encode. Measured on the 2-core box (docs/measurements.md): three 640x480 @ 30 sessions showed 28.4-29.7
fps each with the demo's decoded frames kept, against 26.1-27.7 when each decoded them (one session: within the
box's spread).

All or nothing: frames are kept as they are decoded while the whole video fits in ``budget_bytes``; when it turns
out not to fit (the first frame's size times the frame count, or the running total) the cache empties and stays
off, and the video is decoded as it plays, as without one. A cache that held only part of a loop would make each
session's sequential texture decoder jump (decode forward from the start) every loop.

The frames kept are immutable values (their arrays are made read-only) used by several render threads at once;
``get`` and ``offer`` are thread-safe.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from server.render.decoded_frame import read_prepared

LOG = logging.getLogger("vvcast.render")

#: the default budget (MB): the demo's 60 decoded frames take 95 MB as a renderer keeps them (meshes 32, 512x512
#: RGBA textures 63; server/render/decoded_frame.py)
DEFAULT_BUDGET_MB = 256


def frame_nbytes(frame: Any) -> int:
    """Bytes of the arrays a decoded frame holds (a VolumetricFrame's mesh and texture, a point cloud's points)."""
    if isinstance(frame, np.ndarray):
        return int(frame.nbytes)
    if dataclasses.is_dataclass(frame) and not isinstance(frame, type):
        return sum(frame_nbytes(getattr(frame, f.name)) for f in dataclasses.fields(frame))
    return 0


def freeze(frame: Any) -> None:
    """Make a decoded frame's arrays (a dataclass's, recursively) read-only: shared by threads, never written."""
    if isinstance(frame, np.ndarray):
        frame.flags.writeable = False
    elif dataclasses.is_dataclass(frame) and not isinstance(frame, type):
        for f in dataclasses.fields(frame):
            freeze(getattr(frame, f.name))


class DecodedFrameCache:
    """Frames of a video of ``frame_count`` frames, by index, within ``budget_bytes`` (all or nothing).

    A frame with levels of detail (a point cloud's ``levels``) covers a request for as many levels or fewer; a
    frame decoded with more levels replaces one with fewer.
    """

    def __init__(self, frame_count: int, budget_bytes: int, name: str = "") -> None:
        if frame_count < 1:
            raise ValueError(f"a video has at least one frame, got {frame_count}")
        if budget_bytes < 0:
            raise ValueError(f"the cache's budget must be >= 0 bytes, got {budget_bytes}")
        self.frame_count = frame_count
        self.budget_bytes = budget_bytes
        self.name = name
        self._lock = threading.Lock()
        self._frames: dict[int, Any] = {}
        self._sizes: dict[int, int] = {}
        self.bytes = 0
        self.enabled = budget_bytes > 0

    @property
    def complete(self) -> bool:
        """Whether every frame is kept (no session decodes any more)."""
        return len(self._frames) == self.frame_count

    def get(self, index: int, levels: int | None = None) -> Any | None:
        """Frame ``index`` when kept (with at least ``levels`` levels of detail, when given), else None."""
        with self._lock:
            frame = self._frames.get(index)
        if frame is not None and (levels is None or getattr(frame, "levels", levels) >= levels):
            return frame
        return None

    def offer(self, index: int, frame: Any) -> None:
        """Keep a frame just decoded, if the whole video still fits; turns the cache off for good when it does not."""
        size = frame_nbytes(frame)
        with self._lock:
            if not self.enabled:
                return
            old = self._frames.get(index)
            if old is not None and getattr(frame, "levels", 0) <= getattr(old, "levels", 0):
                return
            total = self.bytes - self._sizes.get(index, 0) + size
            estimate = max(total, size * self.frame_count)
            if estimate > self.budget_bytes:
                self._disable(estimate)
                return
            freeze(frame)
            self._frames[index] = frame
            self._sizes[index] = size
            self.bytes = total
            if self.complete:
                LOG.info("%s: all %d decoded frames kept (%.0f MB)", self.name, self.frame_count, total / 1e6)

    def _disable(self, estimate: int) -> None:
        self.enabled = False
        self._frames.clear()
        self._sizes.clear()
        self.bytes = 0
        LOG.info(
            "%s: decoded frames not kept: about %.0f MB, over the %.0f MB budget (decoded as played)",
            self.name,
            estimate / 1e6,
            self.budget_bytes / 1e6,
        )


class CacheFill:
    """Decodes every frame of ``video`` (a VolumetricVideo or a PointCloudVideo, all its levels) into ``cache`` on
    one background thread, in order (the readers decode sequentially), each through ``prepare`` first when given
    (what a renderer's playback does to each frame it decodes: server/render/decoded_frame.py): a server fills the
    cache as it starts, before its first viewer, instead of during that viewer's first seconds. Filled as played,
    the first loop's decoding (and outlines) ran on the cores that render and encode the first session's frames, in
    the seconds its quality controller measures them (docs/measurements.md, 2026-12-24, "the cache filled at
    start"). Sessions that start meanwhile decode what is not kept yet, as before.

    Stops when the cache turns itself off (the video does not fit), when it is complete, or at :meth:`close`.
    ``seconds`` is how long the fill took (None until it ended)."""

    def __init__(self, video: Any, cache: DecodedFrameCache, prepare: Callable[[Any], Any] | None = None) -> None:
        self.video = video
        self.cache = cache
        self.prepare = prepare
        self.seconds: float | None = None
        self.error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="vvcast-cache-fill", daemon=True)

    def start(self) -> CacheFill:
        self._thread.start()
        return self

    def _run(self) -> None:
        t0 = time.perf_counter()
        reader = self.video.reader()
        try:
            for index in range(self.cache.frame_count):
                if self._stop.is_set() or not self.cache.enabled:
                    return
                if self.cache.get(index) is not None:
                    continue
                self.cache.offer(index, read_prepared(reader, index, self.prepare))
        except Exception as e:  # a frame that cannot be decoded: sessions meet it as they play, and say so
            self.error = f"{type(e).__name__}: {e}"
            LOG.warning("%s: filling the decoded-frame cache stopped: %s", self.cache.name, self.error)
        finally:
            reader.close()
            self.seconds = time.perf_counter() - t0

    def join(self, timeout_s: float | None = None) -> bool:
        """Wait for the fill to end; whether it did within ``timeout_s``."""
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop after the frame being decoded (idempotent)."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)
