"""One render worker per session: a single thread that creates, uses and closes the session's Renderer, so its
GL context never leaves the thread that made it (pyrender/EGL/OSMesa contexts are not thread-safe).

The worker hands the encoder an :class:`av.VideoFrame`: ``yuv420p`` when the renderer converts on the GPU into the
frame's planes (:class:`Yuv420Renderer`), else ``rgba`` read straight into the frame's buffer
(:class:`RgbaRenderer`; a renderer with neither: its ``rgb24`` picture, copied), which the encoder converts with
swscale on its own thread (server/stream/encoder_tuning.py ``yuv420p_frame``). Copying an RGB array into a PyAV
frame (``from_ndarray``) holds the interpreter lock: in a 72 fps stream it was the lock's largest single holder
(docs/measurements.md). Converting here instead kept the render thread, the stream's slowest stage, busy for it (a
Quest-3-class frame of 776x414: 3 ms of about 11 live), while the encoder's thread, a stage of its own that
overlaps with the next render, has time to spare."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import av
import numpy as np

from predictor.pose import Pose
from server.protocol.foveation import FoveationLayout
from server.protocol.viewport import DepthGrid, ViewportBox
from server.render.content_box import ViewportRequest
from server.render.decoded_frame import preparation
from server.render.frame_cache import DEFAULT_BUDGET_MB, CacheFill, DecodedFrameCache
from server.render.mesh_levels_pool import MeshLevelsPool
from server.render.mesh_lod import MAX_ERROR_PX
from server.render.view import View
from server.render.yuv420 import fits as yuv420_fits

if TYPE_CHECKING:
    from server.asset import Asset


class RendererLike(Protocol):
    """What a session's render worker needs of a renderer (server/render/renderer.py's ``Renderer``).

    A renderer may also say which frame of a volumetric video its last render drew, as ``last_content_frame``
    (int, or None for a static asset); one that does not is taken to draw static content. A job with a content
    viewport or a depth grid needs the real renderer's ``viewport`` argument, ``last_viewport`` and ``read_depth``."""

    backend_name: str
    gl_renderer: str

    def render(
        self,
        pose: Pose,
        view: View,
        t_s: float | None = None,
        frame_number: int | None = None,
        foveation: FoveationLayout | None = None,
    ) -> np.ndarray: ...

    def close(self) -> None: ...


class IntoFrameRenderer(RendererLike, Protocol):
    """A renderer that reads its frame straight into a video frame's buffers, of ``output_size``."""

    def output_size(self, view: View, foveation: FoveationLayout | None = None) -> tuple[int, int]: ...


@runtime_checkable
class Yuv420Renderer(IntoFrameRenderer, Protocol):
    """A renderer that converts to the encoder's YUV 4:2:0 itself (the real one: on the GPU, server/render/yuv_pass.py)
    and reads the planes straight into a video frame's buffers, when ``yuv_on_gpu``."""

    yuv_on_gpu: bool

    def render_yuv420(
        self,
        planes: tuple[np.ndarray, np.ndarray, np.ndarray],
        pose: Pose,
        view: View,
        t_s: float | None = None,
        frame_number: int | None = None,
        foveation: FoveationLayout | None = None,
    ) -> None: ...


@runtime_checkable
class RgbaRenderer(IntoFrameRenderer, Protocol):
    """A renderer that reads its frame as RGBA straight into a video frame's buffer (the real one, on Mesa's
    software rasterisers: server/render/framebuffer.py ``read_rgba_into``)."""

    def render_rgba(
        self,
        rows: np.ndarray,
        pose: Pose,
        view: View,
        t_s: float | None = None,
        frame_number: int | None = None,
        foveation: FoveationLayout | None = None,
    ) -> None: ...


@dataclass(frozen=True)
class RenderJob:
    """Render ``pose`` (Unity frame, quaternion xyzw) with ``view`` at volumetric playback time ``t_s``, pack it
    with ``foveation`` when given (docs/foveation.md) and stamp ``frame_number`` into the picture."""

    pose: Pose
    view: View
    t_s: float | None
    frame_number: int
    foveation: FoveationLayout | None = None
    #: draw only the eyes' content boxes (server/render/content_box.py); None: whole eyes
    viewport: ViewportRequest | None = None
    #: (rows, cols) of the depth grid to read back per eye; None: none
    depth_cells: tuple[int, int] | None = None


@dataclass(frozen=True)
class RenderResult:
    video: av.VideoFrame  # yuv420p (converted on the GPU), or rgba / rgb24 (the encoder converts it)
    render_s: float  # render + read back (+ the conversion on the GPU) (s)
    content_frame: int | None = None  # the volumetric video's frame drawn; None: a static asset
    viewport: tuple[ViewportBox, ...] | None = None  # the boxes drawn (frame.viewport); None: whole eyes
    #: the depth grid (frame.depth, encoded) being reduced from the depth read back, on the worker's depth thread
    depth_future: Future[DepthGrid] | None = None


class DefaultRendererFactory:
    """Makes the real Renderer (server/render) of ``asset`` (a path or a loaded asset), imported only when a
    session starts. A volumetric frame that is not decoded in time is not waited for: the newest decoded one is
    drawn (server/render/playback.py), so a slow decode delays the content, never the stream.

    For a loaded volumetric video the renderers it makes share one cache of the video's decoded frames
    (``frame_cache``, server/render/frame_cache.py) of up to ``frame_cache_mb`` MB (0: none), so that a looping
    video is decoded once per server, not every loop of every session. A mesh asset's levels of detail
    (``mesh_levels``, server/render/mesh_levels_pool.py) are built once too, from the first session on, and each
    renderer draws the coarsest that looks within ``mesh_lod_error_px`` of the full mesh (0: full detail always)."""

    def __init__(
        self,
        asset: str | Path | Asset,
        backend: str = "auto",
        frame_cache_mb: float = DEFAULT_BUDGET_MB,
        mesh_lod_error_px: float = MAX_ERROR_PX,
    ) -> None:
        from server.asset import PointCloudVideo, TexturedMesh, VolumetricVideo

        self.asset = asset
        self.backend = backend
        self.mesh_lod_error_px = mesh_lod_error_px
        self.frame_cache: DecodedFrameCache | None = None
        if frame_cache_mb > 0 and isinstance(asset, VolumetricVideo | PointCloudVideo):
            name = str(getattr(asset, "path", "") or type(asset).__name__)
            self.frame_cache = DecodedFrameCache(asset.frame_count, int(frame_cache_mb * 1e6), name=name)
        #: the asset's mesh levels of detail, built in the background once the first session renders
        self.mesh_levels: MeshLevelsPool | None = None
        if mesh_lod_error_px > 0 and isinstance(asset, TexturedMesh | VolumetricVideo):
            self.mesh_levels = MeshLevelsPool(asset)
        #: the decoded-frame cache's fill at start (:meth:`fill_cache`), None until asked
        self.cache_fill: CacheFill | None = None

    def __call__(self) -> RendererLike:
        from server.render.renderer import Renderer

        if self.mesh_levels is not None:
            self.mesh_levels.start()
        return Renderer(
            asset=self.asset,
            backend=self.backend,
            tag=True,
            wait_for_frames=False,
            frame_cache=self.frame_cache,
            mesh_levels=self.mesh_levels,
            max_error_px=self.mesh_lod_error_px,
        )

    def fill_cache(self) -> CacheFill | None:
        """Start decoding the whole video into the decoded-frame cache in the background (a server's start,
        server/render/frame_cache.py ``CacheFill``), each mesh frame prepared as a renderer's playback prepares
        it (server/render/decoded_frame.py); None when there is no cache. Idempotent."""
        if self.frame_cache is None:
            return None
        if self.cache_fill is None:
            self.cache_fill = CacheFill(self.asset, self.frame_cache, preparation(self.asset)).start()
        return self.cache_fill

    def close(self) -> None:
        """Stop building mesh levels and filling the cache (the server's shutdown). Idempotent."""
        if self.cache_fill is not None:
            self.cache_fill.close()
        if self.mesh_levels is not None:
            self.mesh_levels.close()


class RenderWorker:
    """Owns one Renderer on one dedicated thread. Use from one asyncio task at a time.

    A job's depth grid is read back on the render thread and reduced and encoded on a second thread of the
    worker's (no GL there: pure numpy), so that the next frame's render does not wait for it."""

    def __init__(self, make_renderer: Callable[[], RendererLike], name: str = "vvcast-render") -> None:
        self._make = make_renderer
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix=name)
        self._depth_executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"{name}-depth")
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
        renderer = self._renderer
        t0 = time.perf_counter()
        extra = {} if job.viewport is None else {"viewport": job.viewport}  # renderers without viewports still work
        frame = None
        if isinstance(renderer, Yuv420Renderer) and renderer.yuv_on_gpu:
            width, height = renderer.output_size(job.view, job.foveation, **extra)
            if yuv420_fits(width, height):
                frame = av.VideoFrame(width, height, "yuv420p")
                renderer.render_yuv420(
                    _plane_rows(frame),
                    job.pose,
                    job.view,
                    t_s=job.t_s,
                    frame_number=job.frame_number,
                    foveation=job.foveation,
                    **extra,
                )
        if frame is None and isinstance(renderer, RgbaRenderer):
            width, height = renderer.output_size(job.view, job.foveation, **extra)
            frame = av.VideoFrame(width, height, "rgba")
            (rows,) = _plane_rows(frame)
            renderer.render_rgba(
                rows, job.pose, job.view, t_s=job.t_s, frame_number=job.frame_number, foveation=job.foveation, **extra
            )
        if frame is None:
            rgb = renderer.render(
                job.pose, job.view, t_s=job.t_s, frame_number=job.frame_number, foveation=job.foveation, **extra
            )
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        viewport = None
        if job.viewport is not None:
            plan = getattr(renderer, "last_viewport", None)
            viewport = None if plan is None else plan.message()
        depth = None
        if job.depth_cells is not None:
            readback = renderer.read_depth()  # type: ignore[attr-defined]
            rows, cols = job.depth_cells
            depth = self._depth_executor.submit(lambda: readback.grids(rows, cols).message())
        return RenderResult(frame, time.perf_counter() - t0, _content_frame(renderer), viewport, depth)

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
            self._depth_executor.shutdown(wait=False)
            raise
        await asyncio.to_thread(self._executor.shutdown, True)
        await asyncio.to_thread(self._depth_executor.shutdown, True)

    def _close(self) -> None:
        renderer, self._renderer = self._renderer, None
        if renderer is not None:
            renderer.close()

    @property
    def thread(self) -> threading.Thread | None:
        return self._thread


def _plane_rows(frame: av.VideoFrame) -> tuple[np.ndarray, ...]:
    """Each of ``frame``'s planes as a writeable (rows, line size) uint8 view of its own buffer (rows padded)."""
    return tuple(np.frombuffer(p, np.uint8).reshape(p.height, p.line_size) for p in frame.planes)


def _content_frame(renderer: RendererLike) -> int | None:
    """The volumetric frame the renderer's last render drew (None: static content, or a renderer that does not
    say)."""
    index = getattr(renderer, "last_content_frame", None)
    return None if index is None else int(index)
