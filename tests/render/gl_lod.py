"""The renderer's RGBA read into a video frame and its mesh levels of detail on ONE backend (VVCAST_TEST_BACKEND),
run in its own process by test_lod_render.py: the RGBA frame is the RGB render plus an opaque alpha, read into a
PyAV frame's padded rows; a coarser level is drawn where its deviation looks within the pixels asked and the
full mesh where it does not, and what a coarser level draws differs from the full mesh only along the figure's
outline."""

from __future__ import annotations

import asyncio
import os
import time

import av
import numpy as np
import pytest
from scipy import ndimage

import assets
from predictor.pose import Pose
from server.asset import load
from server.protocol import frametag
from server.render.content_box import ViewportRequest
from server.render.mesh_levels_pool import MeshLevelsPool, cache_key, save
from server.render.mesh_lod import build_levels
from server.render.renderer import Renderer
from server.render.view import View
from server.render.worker import DefaultRendererFactory, RenderJob, RenderWorker

BACKEND = os.environ.get("VVCAST_TEST_BACKEND", "egl")
HEAD = Pose(0.0, assets.DEFAULT_HEAD_M, [0, 0, 0, 1])


def _rgba_frame(renderer: Renderer, width: int, height: int, **kwargs: object) -> av.VideoFrame:
    frame = av.VideoFrame(width, height, "rgba")
    plane = frame.planes[0]
    rows = np.frombuffer(plane, np.uint8).reshape(plane.height, plane.line_size)
    renderer.render_rgba(rows, **kwargs)  # type: ignore[arg-type]
    return frame


@pytest.mark.parametrize("size", [(640, 480), (638, 362)])  # 638 * 4 is not a multiple of PyAV's row alignment
def test_the_rgba_read_is_the_rgb_render_with_alpha(size: tuple[int, int]) -> None:
    width, height = size
    with Renderer(assets.default_asset_path(), backend=BACKEND, tag=True) as renderer:
        view = View.mono(width, height)
        rgb = renderer.render(HEAD, view, t_s=0.5, frame_number=77)
        frame = _rgba_frame(renderer, width, height, pose=HEAD, view=view, t_s=0.5, frame_number=77)
        rgba = frame.to_ndarray()
        assert frame.planes[0].line_size >= 4 * width
        np.testing.assert_array_equal(rgba[..., :3], rgb)
        assert (rgba[..., 3] == 255).all()
        assert frametag.decode(rgba[..., :3]) == 77 and (rgb.max(axis=-1) > 0).mean() > 0.02


def test_the_rgba_read_holds_content_boxes() -> None:
    with Renderer(assets.default_asset_path(), backend=BACKEND, tag=True) as renderer:
        view = View.stereo(1280, 480)
        request = ViewportRequest((640, 480), density=1.0, margin_deg=2.0, reserved_top_px=frametag.block_side_px(480))
        rgb = renderer.render(HEAD, view, t_s=0.0, frame_number=9, viewport=request)
        w, h = renderer.output_size(view, None, request)
        rgba = _rgba_frame(renderer, w, h, pose=HEAD, view=view, t_s=0.0, frame_number=9, viewport=request)
        np.testing.assert_array_equal(rgba.to_ndarray()[..., :3], rgb)


def test_the_render_worker_hands_the_encoder_rgba_on_a_software_rasteriser() -> None:
    async def one_frame() -> tuple[str, str, np.ndarray]:
        worker = RenderWorker(DefaultRendererFactory(assets.default_asset_path(), BACKEND, 0, 0))
        await worker.start()
        try:
            result = await worker.render(RenderJob(HEAD, View.mono(320, 240), 0.0, 12))
            return worker.gl_renderer, result.video.format.name, result.video.to_ndarray(format="rgb24")
        finally:
            await worker.close()

    gl_renderer, name, picture = asyncio.run(one_frame())
    if "llvmpipe" in gl_renderer.lower() or "softpipe" in gl_renderer.lower():
        assert name == "rgba"
    assert frametag.decode(picture) == 12


@pytest.fixture(scope="module")
def figure_with_levels(tmp_path_factory: pytest.TempPathFactory) -> tuple[Renderer, MeshLevelsPool]:
    """The demo's static figure with its levels, kept beforehand where the pool looks (the pool's own load path)."""
    figure = load(assets.static_asset_path())
    cache = tmp_path_factory.mktemp("levels")
    save(cache / f"{cache_key(figure)}.npz", [build_levels(figure.mesh)])
    pool = MeshLevelsPool(figure, cache_dir=cache)
    pool.start()
    deadline = time.monotonic() + 60.0
    while pool.get(0) is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert pool.source == "cache"
    renderer = Renderer(figure, backend=BACKEND, tag=False, mesh_levels=pool)
    yield renderer, pool
    renderer.close()
    pool.close()


def _far(distance_m: float) -> Pose:
    """The head ``distance_m`` behind the figure's anchor, at its chest height, looking at it (+z)."""
    return Pose(0.0, np.array([0.0, 1.0, 2.0 - distance_m]), [0, 0, 0, 1])


def test_coarser_levels_far_away_and_full_detail_near(figure_with_levels: tuple[Renderer, MeshLevelsPool]) -> None:
    renderer, pool = figure_with_levels
    levels = pool.get(0)
    assert levels is not None and levels.count >= 3
    renderer.max_error_px = 1.0
    renderer.render(_far(1.0), View.mono(1920, 1080))
    assert renderer.last_mesh_levels == (0,)  # 1 px at 1 m on a big frame: only the full mesh is that close
    renderer.render(_far(6.0), View.mono(320, 240))
    assert renderer.last_mesh_levels[0] >= 1
    renderer.render(_far(6.0), View.stereo(640, 240))
    assert len(renderer.last_mesh_levels) == 2 and min(renderer.last_mesh_levels) >= 1
    renderer.max_error_px = 0.0
    renderer.render(_far(6.0), View.mono(320, 240))
    assert renderer.last_mesh_levels == (0,)


@pytest.mark.parametrize("distance_m", [3.0, 5.0])
def test_a_coarser_level_changes_only_the_outline(
    figure_with_levels: tuple[Renderer, MeshLevelsPool], distance_m: float
) -> None:
    """Within one pixel of error the coarser level's picture is the full mesh's except in a band one pixel either
    side of the figure's outline, and its colours inside are the same texels."""
    renderer, _ = figure_with_levels
    view = View.mono(640, 480)
    renderer.max_error_px = 0.0
    full = renderer.render(_far(distance_m), view)
    renderer.max_error_px = 1.0
    coarse = renderer.render(_far(distance_m), view)
    assert renderer.last_mesh_levels[0] >= 1, "a coarser level is drawn here"
    full_mask, coarse_mask = full.any(axis=-1), coarse.any(axis=-1)
    outline = full_mask ^ ndimage.binary_erosion(full_mask)
    band = ndimage.binary_dilation(outline, iterations=2)
    changed = full_mask ^ coarse_mask
    assert changed.sum() > 0 and not (changed & ~band).any(), "only pixels at the outline change"
    inside = ndimage.binary_erosion(full_mask & coarse_mask, iterations=2)
    difference = np.abs(full[inside].astype(int) - coarse[inside].astype(int)).mean()
    assert difference < 6.0, difference
