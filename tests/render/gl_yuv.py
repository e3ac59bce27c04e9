"""The YUV 4:2:0 conversion pass on ONE backend (VVCAST_TEST_BACKEND), run in its own process by test_yuv_pass.py:
the GPU's planes equal the numpy reference (server/render/yuv_pass.py), agree with swscale (what the encoder was fed
before), land in a PyAV frame's padded planes, and carry the frame tag."""

from __future__ import annotations

import fractions
import os

import av
import numpy as np
import pytest

import assets
from predictor.pose import Pose
from server.protocol import frametag
from server.protocol.foveation import FoveationLayout, FoveationSettings
from server.render.renderer import Renderer
from server.render.view import View
from server.stream.encoder_tuning import yuv420p_frame

BACKEND = os.environ.get("VVCAST_TEST_BACKEND", "egl")
HEAD = Pose(0.0, [0.0, 1.6, 0.5], [0, 0, 0, 1])


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    r = Renderer(assets.default_asset_path(), backend=BACKEND, tag=True, yuv_on_gpu=True)
    yield r
    r.close()


def _frame_planes(width: int, height: int) -> tuple[av.VideoFrame, tuple[np.ndarray, ...]]:
    frame = av.VideoFrame(width, height, "yuv420p")
    planes = tuple(np.frombuffer(p, np.uint8).reshape(p.height, p.line_size) for p in frame.planes)
    return frame, planes


def _visible(planes: tuple[np.ndarray, ...], width: int, height: int) -> list[np.ndarray]:
    return [planes[0][:height, :width], planes[1][: height // 2, : width // 2], planes[2][: height // 2, : width // 2]]


def test_software_rasterisers_convert_on_the_cpu() -> None:
    """On Mesa's llvmpipe/softpipe the pass is slower than swscale (measured), so auto leaves it off there."""
    from server.render.yuv420 import use_gpu_conversion

    with Renderer(assets.default_asset_path(), backend=BACKEND) as r:
        assert r.yuv_on_gpu is use_gpu_conversion(r.gl_renderer)
        if "llvmpipe" in r.gl_renderer.lower() or "softpipe" in r.gl_renderer.lower():
            assert not r.yuv_on_gpu
    assert use_gpu_conversion("NVIDIA H100 PCIe/PCIe/SSE2") and not use_gpu_conversion("llvmpipe (LLVM 15.0.6)")


@pytest.mark.parametrize(
    ("view", "fovea"),
    [(View.mono(640, 480), False), (View.stereo(1032, 552), True), (View.mono(250, 202), False)],
)
def test_planes_equal_the_reference(renderer: Renderer, view: View, fovea: bool) -> None:
    """The same picture read as RGB and converted by the numpy reference: Y, U and V equal it within one level;
    rows padded by PyAV (776 wide: 784 a row) are filled only where the picture is."""
    from server.render.yuv420 import rgb_to_yuv420

    layout = FoveationLayout.for_frame(view.width, view.height, len(view.eyes), FoveationSettings()) if fovea else None
    rgb = renderer.render(HEAD, view, t_s=0.0, foveation=layout)  # no frame number: no tag
    width, height = renderer.output_size(view, layout)
    assert rgb.shape == (height, width, 3)
    frame, planes = _frame_planes(width, height)
    for p in planes:
        p[...] = 7  # the padding keeps what it had
    renderer.render_yuv420(planes, HEAD, view, t_s=0.0, foveation=layout)
    for name, got, want in zip("YUV", _visible(planes, width, height), rgb_to_yuv420(rgb), strict=True):
        diff = np.abs(got.astype(int) - want.astype(int))
        assert diff.max() <= 1, f"{name} differs from the reference by up to {diff.max()}"
    assert (planes[0][:height, :width] > 16).mean() > 0.01, "the figure is in the picture"
    if planes[0].shape[1] > width:
        assert (planes[0][:, width:] == 7).all()
    # what swscale makes of the same RGB (the path this replaces): luma equal within 1, chroma within 12 at
    # the figure's edges (swscale filters the 2x2 blocks slightly differently), equal elsewhere
    sws = av.VideoFrame.from_ndarray(rgb, format="rgb24").reformat(format="yuv420p")
    ref_y = np.frombuffer(sws.planes[0], np.uint8).reshape(height, -1)[:, :width]
    assert np.abs(ref_y.astype(int) - planes[0][:height, :width].astype(int)).max() <= 1
    ref_u = np.frombuffer(sws.planes[1], np.uint8).reshape(height // 2, -1)[:, : width // 2]
    du = np.abs(ref_u.astype(int) - planes[1][: height // 2, : width // 2].astype(int))
    assert du.max() <= 12 and du.mean() < 0.25, (du.max(), du.mean())


def test_tag_in_the_planes_decodes_and_matches_the_rgb_stamp(renderer: Renderer) -> None:
    """The tag stamped into the planes decodes from the luma, and equals swscale's conversion of the stamped RGB."""
    view = View.stereo(1032, 552)
    layout = FoveationLayout.for_frame(view.width, view.height, 2, FoveationSettings())
    width, height = renderer.output_size(view, layout)
    frame, planes = _frame_planes(width, height)
    renderer.render_yuv420(planes, HEAD, view, t_s=0.0, frame_number=123457, foveation=layout)
    assert frametag.decode_luma(planes[0], width, height) == 123457
    rgb = renderer.render(HEAD, view, t_s=0.0, frame_number=123457, foveation=layout)
    sws = av.VideoFrame.from_ndarray(rgb, format="rgb24").reformat(format="yuv420p")
    b = frametag.block_side_px(height)
    strip_y = np.frombuffer(sws.planes[0], np.uint8).reshape(height, -1)[:b, : 32 * b]
    assert np.array_equal(strip_y, planes[0][:b, : 32 * b])
    # and it survives H.264 as the fake headset reads it (luma plane of the decoded frame)
    enc = av.CodecContext.create("libx264", "w")
    enc.width, enc.height, enc.pix_fmt = width, height, "yuv420p"
    enc.options = {"tune": "zerolatency"}
    dec = av.CodecContext.create("h264", "r")
    frame.pts = 0
    decoded = [d for pkt in (*enc.encode(frame), *enc.encode(None)) for d in dec.decode(pkt)]
    y = np.frombuffer(decoded[0].planes[0], np.uint8).reshape(-1, decoded[0].planes[0].line_size)
    assert frametag.decode_luma(y, width, height) == 123457


def test_odd_sizes_are_refused(renderer: Renderer) -> None:
    frame, planes = _frame_planes(250, 202)
    with pytest.raises(ValueError, match="not even"):
        renderer.render_yuv420(planes, HEAD, View.mono(251, 201), t_s=0.0)


@pytest.mark.parametrize("on_gpu", [True, False])
def test_render_worker_hands_the_encoder_the_same_frame(on_gpu: bool) -> None:
    """The session's render worker: with the GPU conversion it hands over the yuv420p frame the pass filled;
    without, the RGBA picture, which the encoder converts with swscale (``yuv420p_frame``, on the encoder's thread).
    Either way, as the encoder gets it, a yuv420p frame whose luma carries the tag, the same picture."""
    import asyncio

    from server.render.worker import RenderJob, RenderWorker

    def make() -> Renderer:
        return Renderer(assets.default_asset_path(), backend=BACKEND, tag=True, yuv_on_gpu=on_gpu)

    async def run() -> av.VideoFrame:
        worker = RenderWorker(make)
        await worker.start()
        try:
            view = View.stereo(1032, 552)
            layout = FoveationLayout.for_frame(view.width, view.height, 2, FoveationSettings())
            result = await worker.render(RenderJob(HEAD, view, 0.0, 99, layout))
            return result.video
        finally:
            await worker.close()

    handed = asyncio.run(run())
    assert handed.format.name == ("yuv420p" if on_gpu else "rgba")
    handed.pts, handed.time_base = 1234, fractions.Fraction(1, 90_000)
    video = yuv420p_frame(handed)
    assert video.format.name == "yuv420p" and (video.width, video.height) == (776, 414)
    assert (video.pts, video.time_base) == (1234, fractions.Fraction(1, 90_000))
    plane = video.planes[0]
    y = np.frombuffer(plane, np.uint8).reshape(-1, plane.line_size)
    assert frametag.decode_luma(y, video.width, video.height) == 99
    assert (y[40:, : video.width] > 16).mean() > 0.01
