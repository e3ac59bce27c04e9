"""Volumetric playback that decodes the NEXT frame ahead on one worker thread while the GL thread renders.

The worker owns the VolumetricReader (sequential Draco + H.264 decoding, no GL); the GL thread only uploads.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor

from server.asset.volumetric import VolumetricFrame, VolumetricVideo


class Prefetcher:
    """``get(i)`` returns frame i (waiting for it if needed) and starts decoding frame i + 1."""

    def __init__(self, video: VolumetricVideo) -> None:
        self.video = video
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vvcast-volumetric-decode")
        self._reader = video.reader()  # touched only on the worker thread from here on
        self._pending: dict[int, Future[VolumetricFrame]] = {}

    def _submit(self, index: int) -> Future[VolumetricFrame]:
        fut = self._pending.get(index)
        if fut is None:
            fut = self._pool.submit(self._reader.frame, index)
            self._pending[index] = fut
        return fut

    def get(self, index: int) -> VolumetricFrame:
        index %= self.video.frame_count
        fut = self._submit(index)
        # forget every other pending frame: they were prefetched for a different playback position
        for i in [i for i in self._pending if i != index]:
            self._pending.pop(i).cancel()
        frame = fut.result()
        del self._pending[index]
        self._submit((index + 1) % self.video.frame_count)
        return frame

    def close(self) -> None:
        for fut in self._pending.values():
            fut.cancel()
        self._pending.clear()
        self._pool.submit(self._reader.close)
        self._pool.shutdown(wait=True)
