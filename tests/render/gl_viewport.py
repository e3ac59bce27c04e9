"""Content viewports and the depth grid on ONE backend (VVCAST_TEST_BACKEND), run in its own process by
test_viewport_render.py: a box rendered off-axis equals the same pixels cropped from the whole eye, the boxes land
where the plan says in a fixed-size frame, the depth of a plane at 2 m reads 2000 mm wherever it is, and no geometry
gives an empty frame."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import assets
from predictor.pose import Pose
from server.asset.types import MeshFrame, TexturedMesh
from server.protocol import frametag
from server.render.content_box import PlacedBox, Rect, ViewportPlan, ViewportRequest
from server.render.renderer import Renderer
from server.render.view import View

BACKEND = os.environ.get("VVCAST_TEST_BACKEND", "egl")
HEAD = Pose(0.0, assets.DEFAULT_HEAD_M, [0, 0, 0, 1])
ORIGIN = Pose(0.0, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))


def plane(z_m: float, half_m: float, faces: bool = True) -> TexturedMesh:
    """A grey square facing the origin at z = ``z_m`` (Unity, m), ``half_m`` from its centre to each side."""
    h = half_m
    p = np.array([[-h, -h, z_m], [h, -h, z_m], [h, h, z_m], [-h, h, z_m]], np.float32)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    f = np.array([[0, 1, 2], [0, 2, 3]], np.uint32) if faces else np.zeros((0, 3), np.uint32)
    return TexturedMesh(Path("plane"), MeshFrame(p, uv, f), np.full((4, 4, 3), 200, np.uint8))


@pytest.fixture(scope="module")
def figure() -> Renderer:
    r = Renderer(assets.default_asset_path(), backend=BACKEND, tag=True)
    yield r
    r.close()


@pytest.mark.parametrize("view", [View.mono(640, 480), View.stereo(1280, 480)])
def test_a_box_rendered_off_axis_equals_the_crop_of_the_whole_eye(figure: Renderer, view: View) -> None:
    whole = figure.render(HEAD, view, t_s=0.0)
    ew = view.width // len(view.eyes)
    boxes = [(0, Rect(250, 60, 140, 330)), (1, Rect(230, 40, 160, 360))][: len(view.eyes)]
    x, placed = 0, []
    for eye, box in boxes:
        placed.append(PlacedBox(eye, box, Rect(x, 8, box.w, box.h)))
        x += box.w
    plan = ViewportPlan((view.width, view.height), (ew, view.height), tuple(placed))
    frame = figure.render(HEAD, view, t_s=0.0, viewport=plan)
    assert frame.shape == (view.height, view.width, 3) and figure.last_viewport is plan
    for b in plan.boxes:
        crop = whole[b.box.y : b.box.y + b.box.h, b.eye * ew + b.box.x : b.eye * ew + b.box.x + b.box.w]
        got = frame[b.video.y : b.video.y + b.video.h, b.video.x : b.video.x + b.video.w]
        differ = (np.abs(crop.astype(int) - got.astype(int)).max(axis=-1) > 40).mean()
        assert differ < 0.002, f"eye {b.eye}: {differ:.4f} of the box differs from the whole eye's pixels"
        assert (crop > 0).any(axis=-1).mean() > 0.05, "the figure is in the box"
    outside = np.ones(frame.shape[:2], bool)
    for b in plan.boxes:
        outside[b.video.y : b.video.y + b.video.h, b.video.x : b.video.x + b.video.w] = False
    assert not frame[outside].any(), "nothing is drawn outside the boxes"


def test_a_request_is_planned_from_the_figure_and_keeps_the_tag(figure: Renderer) -> None:
    view = View.stereo(1280, 480)
    request = ViewportRequest((640, 480), density=1.0, margin_deg=2.0, reserved_top_px=frametag.block_side_px(480))
    frame = figure.render(HEAD, view, t_s=0.0, frame_number=4242, viewport=request)
    plan = figure.last_viewport
    assert frame.shape == (480, 640, 3) and plan is not None and [b.eye for b in plan.boxes] == [0, 1]
    assert frametag.decode(frame) == 4242
    whole = figure.render(HEAD, view, t_s=0.0)
    for b in plan.boxes:  # the box holds all of the figure the eye sees
        eye = whole[:, b.eye * 640 : (b.eye + 1) * 640].any(axis=-1)
        ys, xs = np.nonzero(eye)
        assert b.box.x <= xs.min() and xs.max() < b.box.x + b.box.w
        assert b.box.y <= ys.min() and ys.max() < b.box.y + b.box.h
        assert b.box.w * b.box.h < 0.5 * 640 * 480, "the box is smaller than the eye"
        assert b.video.y >= frametag.block_side_px(480) and b.video.inside(640, 480)


def test_the_depth_of_a_plane_at_2_m_is_2000_mm_where_covered() -> None:
    with Renderer(plane(2.0, 0.5), backend=BACKEND, tag=False, cull_back_faces=False, anchor_m=np.zeros(3)) as r:
        view = View.stereo(1024, 512)
        r.render(ORIGIN, view)
        whole = r.depth_grids(32, 32)
        assert len(whole.grids) == 2
        for grid in whole.grids:
            covered = grid > 0
            assert 0.05 < covered.mean() < 0.9
            assert (grid[covered] == 2000).all(), np.unique(grid)
            assert covered[16, 16] and not covered[0, 0]
        request = ViewportRequest((512, 512), 1.0, margin_deg=1.0, reserved_top_px=8)
        r.render(ORIGIN, view, viewport=request)
        boxed = r.depth_grids(16, 24)
        assert [g.shape for g in boxed.grids] == [(16, 24), (16, 24)]
        for grid in boxed.grids:  # the box is the plane and a margin: mostly covered, 2000 mm
            assert (grid > 0).mean() > 0.7 and (grid[grid > 0] == 2000).all()


def test_the_depth_grid_read_as_integers_is_the_float_reads() -> None:
    """The renderer's depth grid (32-bit normalised read-back) equals the float read-back's reference grid, box by
    box, on the demo figure."""
    from server.render.depth_grid import grid_from_depth

    view = View.stereo(1280, 480)
    request = ViewportRequest((640, 480), 1.0, margin_deg=2.0, reserved_top_px=frametag.block_side_px(480))
    with Renderer(assets.default_asset_path(), backend=BACKEND, tag=False) as r:
        r.render(HEAD, view, t_s=0.0, viewport=request)
        grids = r.depth_grids(32, 32).grids
        assert r.last_viewport is not None and len(r.last_viewport.boxes) == 2
        for eye, projection, (x, y, w, h) in r._draws:
            reference = grid_from_depth(r._framebuffer.read_depth(x, y, w, h), projection, 32, 32)
            assert (reference > 0).mean() > 0.1
            np.testing.assert_array_equal(grids[eye], reference)


def test_no_geometry_gives_an_empty_frame() -> None:
    with Renderer(plane(2.0, 0.5, faces=False), backend=BACKEND, tag=True, anchor_m=np.zeros(3)) as r:
        request = ViewportRequest((640, 480), 1.0, margin_deg=1.0, reserved_top_px=8)
        frame = r.render(ORIGIN, View.stereo(1280, 480), frame_number=7, viewport=request)
        assert r.last_viewport is not None and r.last_viewport.boxes == ()
        assert frametag.decode(frame) == 7
        frame[: frametag.block_side_px(480)] = 0
        assert not frame.any()
        grids = r.depth_grids(32, 32).grids
        assert len(grids) == 2 and not any(g.any() for g in grids)


@pytest.mark.parametrize("on_gpu", [True, False])
def test_the_render_worker_hands_over_the_boxes_and_the_depth(on_gpu: bool) -> None:
    """Through the session's render worker, with and without the GPU's colour conversion: the frame at the video's
    size, the boxes as ``frame.viewport`` carries them, a depth grid per eye; on the GPU path the planes are the
    RGB picture's conversion (within one level)."""
    import asyncio

    from server.render.worker import RenderJob, RenderWorker
    from server.render.yuv420 import rgb_to_yuv420

    view = View.stereo(1280, 480)
    request = ViewportRequest((640, 480), 1.0, margin_deg=2.0, reserved_top_px=frametag.block_side_px(480))

    async def run():
        worker = RenderWorker(lambda: Renderer(assets.default_asset_path(), backend=BACKEND, yuv_on_gpu=on_gpu))
        await worker.start()
        try:
            return await worker.render(RenderJob(HEAD, view, 0.0, 31, None, viewport=request, depth_cells=(32, 32)))
        finally:
            await worker.close()

    result = asyncio.run(run())
    assert (result.video.width, result.video.height) == (640, 480)
    assert result.video.format.name == ("yuv420p" if on_gpu else "rgba")
    assert result.viewport is not None and [b.eye for b in result.viewport] == [0, 1]
    assert result.depth_future is not None
    depth = result.depth_future.result()
    assert len(depth.eyes) == 2 and depth.rows == 32
    # reduced on the worker's depth thread, not the render thread: the same grid as the renderer's own at that pose
    with Renderer(assets.default_asset_path(), backend=BACKEND) as r:
        r.render(HEAD, view, t_s=0.0, frame_number=31, viewport=request)
        assert r.depth_grids(32, 32).message() == depth
    if on_gpu:
        with Renderer(assets.default_asset_path(), backend=BACKEND, tag=True) as r:
            rgb = r.render(HEAD, view, t_s=0.0, frame_number=31, viewport=request)
        planes = [np.frombuffer(p, np.uint8).reshape(p.height, p.line_size) for p in result.video.planes]
        want = rgb_to_yuv420(rgb)
        for got, ref in zip(planes, want, strict=True):
            h, w = ref.shape
            assert np.abs(got[:h, :w].astype(int) - ref.astype(int)).max() <= 1
