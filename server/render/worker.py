"""One render worker per session: a single thread that creates, uses and closes the session's Renderer, so its
GL context never leaves the thread that made it (pyrender/EGL/OSMesa contexts are not thread-safe).

The worker also converts each rendered RGB frame into the encoder's ``yuv420p`` :class:`av.VideoFrame` on its
thread, so the conversion overlaps with the previous frame's encode."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Protocol

import av
import numpy as np

from predictor.pose import Pose
from server.protocol.foveation import FoveationLayout


class RendererLike(Protocol):
    backend_name: str
    gl_renderer: str

    def render(
        self,
        pose: Pose,
        view: Any,
        t_s: float | None = None,
        frame_number: int | None = None,
        foveation: FoveationLayout | None = None,
    ) -> np.ndarray: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class RenderJob:
    """Render ``pose`` (Unity frame, quaternion xyzw) with ``view`` at volumetric playback time ``t_s``, pack it
    with ``foveation`` when given (docs/foveation.md) and stamp ``frame_number`` into the picture."""

    pose: Pose
    view: Any
    t_s: float | None
    frame_number: int
    foveation: FoveationLayout | None = None


@dataclass(frozen=True)
class RenderResult:
    video: av.VideoFrame  # yuv420p
    render_s: float  # render + read back (s)
    convert_s: float  # RGB -> yuv420p (s)


def default_renderer_factory(asset: Any, backend: str = "auto") -> Callable[[], RendererLike]:
    """A factory for the real Renderer (server/render) of ``asset`` (a path or a loaded asset), imported only when a
    session starts. A volumetric frame that is not decoded in time is not waited for: the newest decoded one is
    drawn (server/render/playback.py), so a slow decode delays the content, never the stream."""

    def make() -> RendererLike:
        from server.render.renderer import Renderer

        return Renderer(asset=asset, backend=backend, tag=True, wait_for_frames=False)

    return make


class RenderWorker:
    """Owns one Renderer on one dedicated thread. Use from one asyncio task at a time."""

    def __init__(self, make_renderer: Callable[[], RendererLike], name: str = "vvcast-render") -> None:
        self._make = make_renderer
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix=name)
        self._renderer: RendererLike | None = None
        self._thread: threading.Thread | None = None
        self._closed = False
        self.backend_name = ""
        self.gl_renderer = ""

    async def start(self) -> None:
        """Create the Renderer on the worker thread; re-raises its error (e.g. RendererUnavailable)."""
        loop = asyncio.get_running_loop()
        await loop.run_in_executor(self._executor, self._open)

    def _open(self) -> None:
        self._thread = threading.current_thread()
        self._renderer = self._make()
        self.backend_name = str(getattr(self._renderer, "backend_name", ""))
        self.gl_renderer = str(getattr(self._renderer, "gl_renderer", ""))

    async def render(self, job: RenderJob) -> RenderResult:
        if self._closed or self._renderer is None:
            raise RuntimeError("render worker is not running")
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(self._executor, self._render, job)

    def _render(self, job: RenderJob) -> RenderResult:
        assert self._renderer is not None and threading.current_thread() is self._thread
        t0 = time.perf_counter()
        rgb = self._renderer.render(
            job.pose, job.view, t_s=job.t_s, frame_number=job.frame_number, foveation=job.foveation
        )
        t1 = time.perf_counter()
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24").reformat(format="yuv420p")
        t2 = time.perf_counter()
        return RenderResult(frame, t1 - t0, t2 - t1)

    async def close(self) -> None:
        """Close the Renderer on its thread and join the thread. Idempotent."""
        if self._closed:
            return
        self._closed = True
        loop = asyncio.get_running_loop()
        try:
            await loop.run_in_executor(self._executor, self._close)
        except BaseException:  # failed, or given up on (a close that hangs): do not wait for the thread
            self._executor.shutdown(wait=False)
            raise
        await asyncio.to_thread(self._executor.shutdown, True)

    def _close(self) -> None:
        renderer, self._renderer = self._renderer, None
        if renderer is not None:
            renderer.close()

    @property
    def thread(self) -> threading.Thread | None:
        return self._thread
