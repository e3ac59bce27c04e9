"""Volumetric playback that decodes the NEXT frame ahead on one worker thread while the GL thread renders.

The worker owns the reader (sequential Draco + H.264 decoding, or a point cloud's levels; no GL); the GL thread
only uploads. The read-ahead is one frame: memory does not depend on the sequence's length. With a
:class:`~server.render.frame_cache.DecodedFrameCache` (the server's, shared by its sessions) a frame already kept is
taken from it without decoding, and each frame decoded is offered to it.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from server.render.decoded_frame import read_prepared

if TYPE_CHECKING:
    from server.render.frame_cache import DecodedFrameCache


@dataclass
class _Job:
    index: int
    levels: int | None
    future: Future[Any]

    def covers(self, index: int, levels: int | None) -> bool:
        return self.index == index and (levels is None or self.levels is None or self.levels >= levels)


class Prefetcher:
    """``get(i)`` returns frame i and starts decoding frame i + 1.

    ``video`` is a VolumetricVideo or a PointCloudVideo; for a point cloud ``get(i, levels)`` asks for its
    first ``levels`` levels of detail, and a frame decoded with at least as many levels is used as it is.

    With ``wait=True`` (the default) ``get`` waits for frame i when it is not decoded yet. With ``wait=False``
    (a live server: a frame must not wait for the decoder) it returns the newest frame already decoded instead,
    and frame i once it is ready: a mesh is always shown with its own texture, the content only falls behind
    the clock when decoding cannot keep up, and the decoder never queues more than one frame.

    ``prepare``, when given, is applied on the worker thread to each frame decoded, before it is offered to the
    cache or returned (the renderer's content outline, server/render/content_box.py ``with_outline``).
    """

    def __init__(
        self,
        video: Any,
        wait: bool = True,
        cache: DecodedFrameCache | None = None,
        prepare: Callable[[Any], Any] | None = None,
    ) -> None:
        self.video = video
        self.wait = wait
        self._cache = cache
        self._prepare = prepare
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vvcast-volumetric-decode")
        self._reader = video.reader()  # touched only on the worker thread from here on
        self._job: _Job | None = None
        self._last: Any = None

    def _submit(self, index: int, levels: int | None) -> _Job:
        cached = None if self._cache is None else self._cache.get(index, levels)
        if cached is not None:
            future: Future[Any] = Future()
            future.set_result(cached)
        else:
            future = self._pool.submit(self._decode, index, levels)
        self._job = _Job(index, levels, future)
        return self._job

    def _decode(self, index: int, levels: int | None) -> Any:
        """On the worker thread: frame ``index`` from the reader, offered to the cache."""
        frame = read_prepared(self._reader, index, self._prepare, levels)
        if self._cache is not None:
            self._cache.offer(index, frame)
        return frame

    def _take(self, job: _Job) -> Any:
        frame = job.future.result()
        self._job = None
        self._last = frame
        return frame

    def _ahead(self, index: int, levels: int | None) -> None:
        self._submit((index + 1) % self.video.frame_count, levels)

    def get(self, index: int, levels: int | None = None) -> Any:
        index %= self.video.frame_count
        cached = None if self._cache is None else self._cache.get(index, levels)
        if cached is not None:  # kept by the server: no decoding, no waiting, never an older frame meanwhile
            self._last = cached
            if self._job is None or self._job.future.done():
                self._ahead(index, levels)
            return cached
        job = self._job
        if self.wait or self._last is None:
            if job is None or not job.covers(index, levels):
                if job is not None:
                    job.future.cancel()
                job = self._submit(index, levels)
            frame = self._take(job)
            self._ahead(index, levels)
            return frame
        if job is not None and job.covers(index, levels):
            if not job.future.done():
                return self._last  # still decoding: show the newest frame for now
            frame = self._take(job)
            self._ahead(index, levels)
            return frame
        if job is not None:
            if not job.future.done():
                return self._last  # decoding another frame: let it finish, ask for this one next time
            self._take(job)  # a frame asked for earlier (one behind): newer than the last shown
        self._submit(index, levels)
        return self._last

    def close(self) -> None:
        if self._job is not None:
            self._job.future.cancel()
        self._job = None
        self._pool.submit(self._reader.close)
        self._pool.shutdown(wait=True)
