"""Which volumetric frame each video frame shows (``frame.content_frame``): the renderer's, through the render worker,
into the session's ``frame`` message. Real renderer (Mesa), real render worker, a live server and aiortc peer."""

from __future__ import annotations

import asyncio

import pytest
from server_testkit import Peer, running_server

import assets
from predictor.pose import Pose
from server.asset import VolumetricVideo, load
from server.config import ServerConfig
from server.render.renderer import Renderer
from server.render.view import View
from server.render.worker import DefaultRendererFactory, RenderJob, RenderWorker

pytestmark = pytest.mark.timeout(180)
HEAD = Pose(0.0, [0.0, 1.6, 0.0], [0.0, 0.0, 0.0, 1.0])  # Unity frame, quaternion x, y, z, w


@pytest.fixture(scope="module")
def video() -> VolumetricVideo:
    asset = load(assets.default_asset_path())
    assert isinstance(asset, VolumetricVideo), "the default asset is the demo's volumetric video"
    return asset


def test_a_waiting_renderer_draws_the_frame_of_the_playback_time(video):
    with Renderer(video, wait_for_frames=True) as r:
        assert r.last_content_frame is None  # nothing drawn yet
        for t_s in (0.0, 0.5, 1.0, 2.5):
            r.render(HEAD, View.mono(64, 48), t_s=t_s)
            assert r.last_content_frame == video.index_at(t_s)


def test_a_static_asset_has_no_content_frame():
    with Renderer(assets.static_asset_path("drc")) as r:
        r.render(HEAD, View.mono(64, 48), t_s=1.0)
        assert r.last_content_frame is None


def test_the_worker_reports_the_frame_drawn_even_when_it_lags_the_playback_time(video):
    """The server's renderer (no waiting for the decoder) may draw an older frame than the time asks for: the
    result names the one drawn, never the one asked for."""

    async def main() -> list[int | None]:
        worker = RenderWorker(DefaultRendererFactory(video), name="vvcast-render-test")
        await worker.start()
        try:
            drawn = []
            for n in range(12):
                result = await worker.render(RenderJob(HEAD, View.mono(64, 48), n / video.fps, n))
                drawn.append(result.content_frame)
            return drawn
        finally:
            await worker.close()

    drawn = asyncio.run(main())
    assert all(isinstance(i, int) and 0 <= i < video.frame_count for i in drawn), drawn
    assert all(i <= video.index_at(n / video.fps) for n, i in enumerate(drawn)), drawn  # never ahead of the time
    assert drawn == sorted(drawn) and drawn[-1] > 0, drawn  # it plays on


def test_frame_messages_carry_the_content_frame():
    async def main() -> list[dict]:
        async with running_server(ServerConfig(fps=30, adapt=False)) as (url, _state):
            peer = Peer(url)
            await peer.connect()
            await peer.hello(width=160, height=120)
            await peer.start_video()
            await peer.wait_frames(20)
            await peer.close()
            return list(peer.messages["frame"])

    frames = asyncio.run(main())
    assert len(frames) >= 20
    content = [m["content_frame"] for m in frames]
    assert all(isinstance(i, int) and i >= 0 for i in content), content
    assert max(content) > 0, content  # the video plays: not frame 0 over and over
