"""The off-screen renderer: an asset drawn at a head pose into an RGB frame (mono or side-by-side stereo).

Own minimal GL path (one unlit textured or vertex-coloured draw per eye, or point splats for a point cloud, into a
single-sampled framebuffer, buffers and texture updated in place) on a context made by pyrender's EGL/OSMesa
platforms. pyrender's own OffscreenRenderer with
RenderFlags.FLAT is the test oracle (tests/render/gl_checks.py, run by tests/render/test_render_backends.py):
same camera, same image.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from predictor.pose import Pose
from server.asset import Asset, PointCloudVideo, TexturedMesh, VolumetricVideo, load
from server.protocol import frametag
from server.protocol.foveation import FoveationLayout
from server.render.backend import RendererUnavailable, create_context, release_context, select_backend
from server.render.camera import CONTENT_ANCHOR_M, model_matrix_gl, view_matrix_gl
from server.render.content_box import (
    ViewportPlan,
    ViewportRequest,
    box_corners_m,
    eye_draws,
    frame_bounds,
    mesh_bounds,
    mesh_outline,
)
from server.render.content_box import plan as plan_viewport
from server.render.decoded_frame import preparation
from server.render.depth_grid import DepthGrids, DepthReadback
from server.render.frame_cache import DecodedFrameCache
from server.render.mesh_levels_pool import MeshLevelsPool
from server.render.mesh_lod import MAX_ERROR_PX, MIN_DISTANCE_M, MeshLevels, single_level
from server.render.view import View

__all__ = ["Renderer", "RendererUnavailable"]

#: clip-space y flip, so that glReadPixels' bottom-up rows come out top-first
_FLIP_Y = np.diag([1.0, -1.0, 1.0, 1.0])
#: a splat's side is this many times the point spacing of the levels drawn (they overlap, so no hole shows)
SPLAT_SCALE = 1.6
#: the levels of detail drawn are the coarsest whose spacing looks this many pixels or less at the cloud's
#: nearest point ...
POINT_SPACING_PX = 2.0
#: ... but no more points than this (llvmpipe sets up a point in about 0.3-0.4 us: this keeps a frame near 20 ms)
MAX_POINTS = 60_000
MAX_SPLAT_PX = 64.0


class Renderer:
    """Renders one asset. Not thread-safe: create, use and close it on ONE thread (it owns the GL context).

    Args:
        asset: a path ``server.asset.load`` accepts, or an already loaded asset (a TexturedMesh or
            VolumetricVideo: immutable, so many renderers may share one and skip re-validating it). The server
            hands in the default asset (server.asset.default) when none is configured.
        backend: "auto" (EGL first, then OSMesa), "egl" or "osmesa".
        tag: stamp the in-band frame tag (docs/frametag.md) when ``render`` gets a frame_number.
        anchor_m: where the asset's local origin goes in the Unity world (m); default CONTENT_ANCHOR_M.
        cull_back_faces: skip triangles facing away (half the cost on llvmpipe). Needs the winding rule of
            docs/assets.md (counter-clockwise seen from outside, on the coordinates as stored); off for
            meshes that break it.
        point_spacing_px, max_points: a point cloud's level of detail (docs/rendering.md): the coarsest levels
            whose point spacing looks ``point_spacing_px`` or less at the cloud's nearest point, within
            ``max_points`` points (None: no limit).
        wait_for_frames: a volumetric frame not decoded yet is waited for (True), or the newest decoded one is
            drawn meanwhile (False: the server's choice, so that a slow decode delays the content, not the
            frame; server/render/playback.py).
        frame_cache: decoded frames of the asset kept for every renderer of it (server/render/frame_cache.py:
            the server's one per asset), or None to decode every frame as it plays.
        yuv_on_gpu: whether ``render_yuv420`` is the way to get the encoder's frames from this renderer (the
            conversion on the GPU, server/render/yuv_pass.py); None: on hardware GPUs, not on Mesa's software
            rasterisers (where swscale is faster).
        mesh_levels: the asset's mesh levels of detail (server/render/mesh_levels_pool.py: the server's one per
            asset), or None to draw every mesh at full detail. A frame whose levels are not built yet is drawn at
            full detail.
        max_error_px: with ``mesh_levels``, each eye draws the coarsest level whose deviation looks this many
            pixels or less from the content's nearest point (server/render/mesh_lod.py).
    """

    def __init__(
        self,
        asset: str | Path | Asset,
        backend: str = "auto",
        tag: bool = True,
        anchor_m: np.ndarray | None = None,
        cull_back_faces: bool = True,
        point_spacing_px: float = POINT_SPACING_PX,
        max_points: int | None = MAX_POINTS,
        wait_for_frames: bool = True,
        frame_cache: DecodedFrameCache | None = None,
        yuv_on_gpu: bool | None = None,
        mesh_levels: MeshLevelsPool | None = None,
        max_error_px: float = MAX_ERROR_PX,
    ) -> None:
        self.backend_name = select_backend(backend)
        if isinstance(asset, TexturedMesh | VolumetricVideo | PointCloudVideo):
            self.asset: Asset = asset
        else:
            self.asset = load(asset)
        self.tag = tag
        self.cull_back_faces = cull_back_faces
        self.point_spacing_px = point_spacing_px
        self.max_points = max_points
        self._anchor_m = np.asarray(CONTENT_ANCHOR_M if anchor_m is None else anchor_m, dtype=float)
        self._model = model_matrix_gl(self._anchor_m)
        self._platform = create_context(self.backend_name, 64, 64)
        from OpenGL import GL

        from server.render.glprogram import PointSplatProgram, UnlitProgram, VertexColourProgram
        from server.render.gpu_mesh import GpuMesh, GpuPoints

        self._gl = GL
        self.gl_renderer: str = GL.glGetString(GL.GL_RENDERER).decode(errors="replace")
        self.gl_version: str = GL.glGetString(GL.GL_VERSION).decode(errors="replace")
        from server.render.yuv420 import use_gpu_conversion

        self.yuv_on_gpu = use_gpu_conversion(self.gl_renderer) if yuv_on_gpu is None else yuv_on_gpu
        self._points = isinstance(self.asset, PointCloudVideo)
        vertex_colour = isinstance(self.asset, VolumetricVideo) and self.asset.colour == "vertex"
        if self._points:
            self._program = PointSplatProgram()
            self._mesh = GpuPoints()
        else:
            self._program = VertexColourProgram() if vertex_colour else UnlitProgram()
            self._mesh = GpuMesh()
        self._framebuffer = None
        self._foveation_pass = None
        self._yuv_pass = None
        self._shown_index: int | None = None
        self._mesh_levels = mesh_levels
        self.max_error_px = max_error_px
        #: the levels of the mesh on the GPU (one level until the pool has built the frame's)
        self._levels: MeshLevels | None = None
        #: the mesh level each eye drew in the last render (0: full detail); empty for a point cloud
        self.last_mesh_levels: tuple[int, ...] = ()
        #: the last render's eyes and what it drew of them: (eye, projection, (x, y, w, h) in the framebuffer)
        self._eye_count = 0
        self._draws: list[tuple[int, np.ndarray, tuple[int, int, int, int]]] = []
        self._shown_levels = 0
        self._prefetch = None
        #: asset-local bounds (lo, hi; Unity, m) of the geometry shown, None when it has none; its outline for the
        #: content viewports ((N, 3) points whose convex hull holds it, server/render/content_box.py); the last
        #: render's content viewports (None: whole eyes)
        self._bounds_m: tuple[np.ndarray, np.ndarray] | None = None
        self._outline_m: np.ndarray | None = None
        self.last_viewport: ViewportPlan | None = None
        #: the volumetric video's frame index the last render drew (with ``wait_for_frames=False`` it may be older
        #: than the one its playback time asked for); None for a static mesh or before the first render
        self.last_content_frame: int | None = None
        #: seconds spent in the last render: "frame" (decode wait + upload), "draw", "read"
        self.last_timings_s: dict[str, float] = {}
        #: a point cloud's last render: the levels and points drawn and their spacing (m)
        self.last_points: dict[str, float] = {}
        if isinstance(self.asset, PointCloudVideo):
            self._bounds_m = (np.asarray(self.asset.bounds_m[0]), np.asarray(self.asset.bounds_m[1]))
            self._outline_m = box_corners_m(*self._bounds_m)
        if isinstance(self.asset, TexturedMesh):
            self._bounds_m = mesh_bounds(self.asset.mesh)
            self._outline_m = mesh_outline(self.asset.mesh)
            self._set_mesh(0, self.asset.mesh)
            self._mesh.set_texture(self.asset.texture)
        else:
            from server.render.playback import Prefetcher

            # the hull and the RGBA texture on the decoder's thread, not the GL one
            prepare = preparation(self.asset)
            self._prefetch = Prefetcher(self.asset, wait=wait_for_frames, cache=frame_cache, prepare=prepare)
            self._show(0)
        self._closed = False

    @property
    def frame_count(self) -> int:
        """1 for a static mesh, else the volumetric video's frame count."""
        return 1 if isinstance(self.asset, TexturedMesh) else self.asset.frame_count

    def _show(self, index: int, levels: int | None = None) -> None:
        if self._prefetch is None:
            return
        if self._points:
            if index == self._shown_index and self._shown_levels >= (levels or 1):
                return
            frame = self._prefetch.get(index, levels)
            if frame.index != self._shown_index or frame.levels != self._shown_levels:
                self._mesh.set_points(frame.points)
            self._shown_levels = frame.levels
        else:
            if index == self._shown_index:
                return
            frame = self._prefetch.get(index)
            if frame.index != self._shown_index:
                outline = frame.outline_m
                self._bounds_m = frame_bounds(frame.mesh, outline)
                self._outline_m = (
                    outline if outline is not None or self._bounds_m is None else box_corners_m(*self._bounds_m)
                )
                self._set_mesh(frame.index, frame.mesh)
                if frame.texture is not None:
                    self._mesh.set_texture(frame.texture)
        self._shown_index = frame.index

    def _set_mesh(self, index: int, mesh: Any) -> None:
        """Upload frame ``index``'s mesh: with its levels when the pool has them."""
        levels = None if self._mesh_levels is None else self._mesh_levels.get(index)
        self._levels = levels if levels is not None else single_level(mesh)
        self._mesh.set_mesh(self._levels.mesh)

    def _refresh_levels(self) -> None:
        """Pick up the shown mesh's levels once the pool has built them (a static mesh, or a frame shown before)."""
        if self._mesh_levels is None or self._levels is None or self._levels.count > 1:
            return
        index = 0 if isinstance(self.asset, TexturedMesh) else self._shown_index
        levels = None if index is None else self._mesh_levels.get(index)
        if levels is not None:
            self._levels = levels
            self._mesh.set_mesh(levels.mesh)

    def _mesh_level(self, pose: Pose, projection: np.ndarray, height_px: int) -> int:
        """The level to draw for an eye drawn ``height_px`` high with ``projection`` (server/render/mesh_lod.py)."""
        levels = self._levels
        if levels is None or levels.count == 1 or self._bounds_m is None:
            return 0
        f_px = abs(float(projection[1, 1])) * height_px / 2.0
        return levels.choose(f_px / self._nearest_m(pose), self.max_error_px)

    def _nearest_m(self, pose: Pose) -> float:
        """The distance (m) from the head to the nearest point of the shown content's bounds, at least
        MIN_DISTANCE_M: what a level of detail is chosen by (a mesh's, a point cloud's)."""
        assert self._bounds_m is not None
        lo, hi = self._bounds_m[0] + self._anchor_m, self._bounds_m[1] + self._anchor_m
        eye = np.asarray(pose.position_m, dtype=float)
        return max(float(np.linalg.norm(eye - np.clip(eye, lo, hi))), MIN_DISTANCE_M)

    def _focal_px(self, view: View) -> float:
        """The largest focal length in pixels of the view's eyes (vertical)."""
        return max(abs(float(eye.projection[1, 1])) * view.height / 2.0 for eye in view.eyes)

    def _point_levels(self, pose: Pose, view: View, index: int) -> int:
        """How many levels of detail of frame ``index`` to draw for this pose and view."""
        video = self.asset
        assert isinstance(video, PointCloudVideo)
        nearest = self._nearest_m(pose)  # the cloud's own bounds (self._bounds_m)
        f_px = self._focal_px(view)
        levels = video.levels
        for k, spacing in enumerate(video.spacing_m):
            if spacing * f_px / nearest <= self.point_spacing_px:
                levels = k + 1
                break
        if self.max_points is not None:
            while levels > 1 and video.points_up_to(index, levels) > self.max_points:
                levels -= 1
        return levels

    def _target(self, width: int, height: int):
        from server.render.framebuffer import Framebuffer

        fb = self._framebuffer
        if fb is None or (fb.width, fb.height) != (width, height):
            if fb is not None:
                fb.delete()
            fb = self._framebuffer = Framebuffer(width, height)
        return fb

    def output_size(
        self,
        view: View,
        foveation: FoveationLayout | None = None,
        viewport: ViewportPlan | ViewportRequest | None = None,
    ) -> tuple[int, int]:
        """(width, height) of the frame ``render`` returns for ``view`` (the packed size when foveated, the video
        size with content viewports)."""
        if viewport is not None:
            return viewport.video_size
        return foveation.packed_size if foveation is not None else (view.width, view.height)

    def read_depth(self) -> DepthReadback:
        """The last render's depth, read back per eye of its view over what that eye drew (its whole eye, or its
        content box), for :meth:`DepthReadback.grids` (server/render/depth_grid.py) on any thread."""
        if self._framebuffer is None:
            raise RuntimeError("Renderer.read_depth before any render")
        self._platform.make_current()
        draws = tuple(
            (eye, projection, self._framebuffer.read_depth_u32(x, y, w, h))
            for eye, projection, (x, y, w, h) in self._draws
        )
        return DepthReadback(self._eye_count, draws)

    def depth_grids(self, rows: int, cols: int) -> DepthGrids:
        """The last render's depth as a grid per eye of its view (:meth:`read_depth`, reduced here); an eye not
        drawn (no box) has no surface anywhere."""
        return self.read_depth().grids(rows, cols)

    def render(
        self,
        pose: Pose,
        view: View,
        t_s: float | None = None,
        frame_number: int | None = None,
        foveation: FoveationLayout | None = None,
        viewport: ViewportPlan | ViewportRequest | None = None,
    ) -> np.ndarray:
        """The frame for ``pose`` (Unity frame, quaternion x, y, z, w): (view.height, view.width, 3) uint8, or with
        ``foveation`` the eyes rendered at the view's size and packed (``foveation.packed_size``; docs/foveation.md).

        ``t_s``: volumetric playback time in seconds (loops at the video's own frame rate; None -> frame 0).
        ``frame_number``: stamped as the in-band tag (into the packed frame when foveated) when not None and tagging
        is on (and the frame is at least 32 blocks wide).
        ``viewport``: draw only the eyes' content boxes into a video frame of its size (server/render/content_box.py;
        a request is planned from the shown frame's bounds; not combined with ``foveation``; ``last_viewport``).
        """
        t0 = time.perf_counter()
        fb, frame_s = self._draw(pose, view, t_s, foveation, viewport)
        t2 = time.perf_counter()
        frame = fb.read_rgb()
        t3 = time.perf_counter()
        if self.tag and frame_number is not None and frametag.fits(frame):
            frametag.stamp(frame, frame_number)
        self.last_timings_s = {"frame": frame_s, "draw": t2 - t0 - frame_s, "read": t3 - t2}
        return frame

    def render_rgba(
        self,
        rows: np.ndarray,
        pose: Pose,
        view: View,
        t_s: float | None = None,
        frame_number: int | None = None,
        foveation: FoveationLayout | None = None,
        viewport: ViewportPlan | ViewportRequest | None = None,
    ) -> None:
        """``render``'s frame read as RGBA (alpha 255) into ``rows``: (H, >= 4 W) uint8, e.g. a PyAV ``rgba``
        frame's plane (server/render/framebuffer.py ``read_rgba_into``), for ``(W, H) = output_size(view,
        foveation, viewport)``; the tag stamped as ``render`` stamps it."""
        t0 = time.perf_counter()
        fb, frame_s = self._draw(pose, view, t_s, foveation, viewport)
        t2 = time.perf_counter()
        fb.read_rgba_into(rows)
        t3 = time.perf_counter()
        if self.tag and frame_number is not None and frametag.fits_size(fb.width, fb.height):
            pixels = rows[: fb.height].reshape(fb.height, -1, 4)[:, : fb.width, :3]
            frametag.stamp(pixels, frame_number)
        self.last_timings_s = {"frame": frame_s, "draw": t2 - t0 - frame_s, "read": t3 - t2}

    def render_yuv420(
        self,
        planes: tuple[np.ndarray, np.ndarray, np.ndarray],
        pose: Pose,
        view: View,
        t_s: float | None = None,
        frame_number: int | None = None,
        foveation: FoveationLayout | None = None,
        viewport: ViewportPlan | ViewportRequest | None = None,
    ) -> None:
        """``render``'s frame converted to YUV 4:2:0 on the GPU (BT.601, video range; server/render/yuv_pass.py)
        and read into ``planes``: Y (H, >= W), U and V (H/2, >= W/2) uint8 rows, e.g. a PyAV ``yuv420p`` frame's
        planes, for ``(W, H) = output_size(view, foveation, viewport)`` (both even). The tag is stamped as ``render``
        stamps it, in the planes (the same code values swscale gives the stamped RGB frame)."""
        t0 = time.perf_counter()
        fb, frame_s = self._draw(pose, view, t_s, foveation, viewport)
        if self._yuv_pass is None:
            from server.render.yuv_pass import Yuv420Pass

            self._yuv_pass = Yuv420Pass()
        self._yuv_pass.run(fb)
        t2 = time.perf_counter()
        self._yuv_pass.read(planes)
        t3 = time.perf_counter()
        if self.tag and frame_number is not None and frametag.fits_size(fb.width, fb.height):
            frametag.stamp_yuv420(planes, fb.width, fb.height, frame_number)
        self.last_timings_s = {"frame": frame_s, "draw": t2 - t0 - frame_s, "read": t3 - t2}

    def _draw(
        self,
        pose: Pose,
        view: View,
        t_s: float | None,
        foveation: FoveationLayout | None,
        viewport: ViewportPlan | ViewportRequest | None = None,
    ) -> tuple[Any, float]:
        """Draw the frame (and pack it when foveated): the framebuffer that holds it, and the seconds spent getting
        the asset's frame (decode wait + upload) before drawing."""
        if self._closed:
            raise RuntimeError("Renderer.render called after close()")
        if viewport is not None and foveation is not None:
            raise ValueError("Renderer.render: content viewports are not combined with foveation")
        eye_size = (view.width // len(view.eyes), view.height)
        if isinstance(viewport, ViewportPlan) and viewport.eye_size != eye_size:
            raise ValueError(f"Renderer.render: viewport eye size {viewport.eye_size} does not match the view's eyes")
        if foveation is not None and (
            foveation.views != len(view.eyes) or foveation.eye_size != (view.width // len(view.eyes), view.height)
        ):
            raise ValueError(f"Renderer.render: foveation layout {foveation} does not match the view's eyes")
        gl = self._gl
        t0 = time.perf_counter()
        self._platform.make_current()
        levels = 0
        if isinstance(self.asset, VolumetricVideo):
            self._show(0 if t_s is None else self.asset.index_at(t_s))
            self._refresh_levels()
        elif isinstance(self.asset, PointCloudVideo):
            index = 0 if t_s is None else self.asset.index_at(t_s)
            levels = self._point_levels(pose, view, index)
            self._show(index, levels)
            levels = min(levels, self._shown_levels)  # a frame decoded with fewer levels may be shown meanwhile
        else:
            self._refresh_levels()
        frame_s = time.perf_counter() - t0
        self.last_content_frame = self._shown_index
        if isinstance(viewport, ViewportRequest):
            viewport = plan_viewport(viewport, self._outline_m, self._anchor_m, pose, view.eyes, eye_size)
        self.last_viewport = viewport
        draws = eye_draws(view.eyes, view.viewports(), viewport)
        fb = self._target(*(viewport.video_size if viewport is not None else (view.width, view.height)))
        self._eye_count = len(view.eyes)
        self._draws = [(k, proj, rect) for k, _, proj, rect in draws]
        fb.bind()
        # The mirror S (Unity -> OpenGL) and the clip-space y flip each reverse the winding, so together
        # they keep it: a face counter-clockwise from outside on the stored coordinates is counter-clockwise
        # on screen.
        if self.cull_back_faces and not self._points:
            gl.glEnable(gl.GL_CULL_FACE)
            gl.glCullFace(gl.GL_BACK)
            gl.glFrontFace(gl.GL_CCW)
        else:
            gl.glDisable(gl.GL_CULL_FACE)
        gl.glEnable(gl.GL_DEPTH_TEST)
        gl.glDepthFunc(gl.GL_LESS)
        gl.glViewport(0, 0, fb.width, fb.height)
        gl.glClearColor(0.0, 0.0, 0.0, 1.0)
        gl.glClear(gl.GL_COLOR_BUFFER_BIT | gl.GL_DEPTH_BUFFER_BIT)
        gl.glUseProgram(self._program.id)
        count = None
        if self._points:
            assert isinstance(self.asset, PointCloudVideo) and self._shown_index is not None
            gl.glEnable(gl.GL_PROGRAM_POINT_SIZE)
            count = self.asset.points_up_to(self._shown_index, levels)
            spacing = self.asset.spacing_m[levels - 1]
            self.last_points = {"levels": levels, "points": count, "spacing_m": spacing}
        mesh_levels = []
        for _, eye, projection, (x, y, w, h) in draws:
            mvp = _FLIP_Y @ projection @ view_matrix_gl(pose, eye.eye_offset_m) @ self._model
            gl.glViewport(x, y, w, h)
            gl.glUniformMatrix4fv(self._program.mvp, 1, gl.GL_TRUE, mvp.astype(np.float32))
            if self._points:
                f_px = abs(float(projection[1, 1])) * h / 2.0
                gl.glUniform1f(self._program.splat_px_m, SPLAT_SCALE * spacing * f_px)
                gl.glUniform1f(self._program.max_splat_px, MAX_SPLAT_PX)
                self._mesh.draw(count)
            else:
                level = self._mesh_level(pose, projection, h)
                mesh_levels.append(level)
                assert self._levels is not None
                self._mesh.draw(*self._levels.faces[level])
        self.last_mesh_levels = tuple(mesh_levels)
        if foveation is not None:
            if self._foveation_pass is None:
                from server.render.foveation_pass import FoveationPass

                self._foveation_pass = FoveationPass()
            fb = self._foveation_pass.run(fb, foveation)
        return fb, frame_s

    def close(self) -> None:
        if getattr(self, "_closed", True):
            return
        self._closed = True
        if self._prefetch is not None:
            self._prefetch.close()
        self._platform.make_current()
        if self._framebuffer is not None:
            self._framebuffer.delete()
        if self._foveation_pass is not None:
            self._foveation_pass.delete()
        if self._yuv_pass is not None:
            self._yuv_pass.delete()
        self._mesh.delete()
        self._program.delete()
        release_context(self.backend_name, self._platform)

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
