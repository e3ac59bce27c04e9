"""Volumetric playback that decodes the NEXT frame ahead on one worker thread while the GL thread renders.

The worker owns the reader (sequential Draco + H.264 decoding, or a point cloud's levels; no GL); the GL thread
only uploads. The read-ahead is one frame: memory does not depend on the sequence's length.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any


class Prefetcher:
    """``get(i)`` returns frame i (waiting for it if needed) and starts decoding frame i + 1.

    ``video`` is a VolumetricVideo or a PointCloudVideo; for a point cloud ``get(i, levels)`` asks for its
    first ``levels`` levels of detail, and a frame prefetched with at least as many levels is used as it is.
    """

    def __init__(self, video: Any) -> None:
        self.video = video
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vvcast-volumetric-decode")
        self._reader = video.reader()  # touched only on the worker thread from here on
        self._pending: dict[int, tuple[Any, Future[Any]]] = {}

    def _submit(self, index: int, levels: Any) -> Future[Any]:
        entry = self._pending.get(index)
        if entry is not None and (levels is None or entry[0] is None or entry[0] >= levels):
            return entry[1]
        args = (index,) if levels is None else (index, levels)
        fut = self._pool.submit(self._reader.frame, *args)
        self._pending[index] = (levels, fut)
        return fut

    def get(self, index: int, levels: int | None = None) -> Any:
        index %= self.video.frame_count
        fut = self._submit(index, levels)
        # forget every other pending frame: they were prefetched for a different playback position
        for i in [i for i in self._pending if i != index]:
            self._pending.pop(i)[1].cancel()
        frame = fut.result()
        del self._pending[index]
        self._submit((index + 1) % self.video.frame_count, levels)
        return frame

    def close(self) -> None:
        for _, fut in self._pending.values():
            fut.cancel()
        self._pending.clear()
        self._pool.submit(self._reader.close)
        self._pool.shutdown(wait=True)
