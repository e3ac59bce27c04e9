"""The render threads parse no Python, on ONE backend (VVCAST_TEST_BACKEND), in a fresh process of its own
(test_render_threads.py), so that every GL binding is looked up for the first time on a render thread.

CPython 3.11 keeps the AST constructor's recursion depth in one counter per interpreter, not per thread: two
threads inside ``ast.parse`` at once can fail one of them with "SystemError: AST constructor recursion depth
mismatch". A PyOpenGL that parses its type declarations on first use (4.0.0 does, with ``ast.parse``) made a
session's renderer fail to start that way whenever another thread parsed at the same moment. These checks record
every ``ast.parse`` call and the thread it ran on while two sessions' render workers start side by side and draw
whole eyes, content boxes and depth grids, through the GPU's colour conversion and the RGBA read."""

from __future__ import annotations

import ast
import asyncio
import os
import threading

import pytest

import assets
from predictor.pose import Pose
from server.protocol import frametag
from server.render.content_box import ViewportRequest
from server.render.view import View
from server.render.worker import DefaultRendererFactory, RenderJob, RenderWorker

BACKEND = os.environ.get("VVCAST_TEST_BACKEND", "egl")
HEAD = Pose(0.0, assets.DEFAULT_HEAD_M, [0, 0, 0, 1])


@pytest.fixture
def parses_off_main() -> list[str]:
    """Names of the threads other than the main one that called ``ast.parse`` while the test ran."""
    calls: list[str] = []
    parse = ast.parse

    def recording(*args, **kwargs):
        if threading.current_thread() is not threading.main_thread():
            calls.append(f"{threading.current_thread().name}: {str(args[0])[:60]!r}")
        return parse(*args, **kwargs)

    ast.parse = recording
    yield calls
    ast.parse = parse


def test_two_sessions_render_threads_parse_nothing(parses_off_main: list[str]) -> None:
    """The first frames of two render workers started at once (whole eyes, then content boxes with a depth grid,
    on the GPU's YUV path and on the RGBA read): no ``ast.parse`` on either thread."""
    from server.render.renderer import Renderer

    view = View.stereo(1280, 480)
    request = ViewportRequest((640, 480), 1.0, margin_deg=2.0, reserved_top_px=frametag.block_side_px(480))
    factory = DefaultRendererFactory(assets.default_asset_path(), BACKEND, 0, 0)

    async def session(make) -> tuple[int, int]:
        worker = RenderWorker(make)
        await worker.start()
        try:
            whole = await worker.render(RenderJob(HEAD, view, 0.0, 1))
            boxes = await worker.render(RenderJob(HEAD, view, 0.0, 2, None, viewport=request, depth_cells=(16, 16)))
            assert boxes.viewport is not None and boxes.depth_future is not None
            await asyncio.wrap_future(boxes.depth_future)  # the grid is reduced on the worker's depth thread
            return whole.video.width, boxes.video.width
        finally:
            await worker.close()

    async def both():
        on_gpu = lambda: Renderer(assets.default_asset_path(), backend=BACKEND, yuv_on_gpu=True)  # noqa: E731
        return await asyncio.gather(session(factory), session(on_gpu))

    widths = asyncio.run(both())
    assert widths == [(1280, 640), (1280, 640)]
    assert parses_off_main == [], "Python parsed on a render thread:\n" + "\n".join(parses_off_main[:10])
