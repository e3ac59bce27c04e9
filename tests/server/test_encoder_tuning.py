"""The frame tag survives the product's VP8 settings (and fails with aiortc's own, the reason they differ)."""

from __future__ import annotations

import fractions

import av
import pytest

import assets
from server.protocol import frametag
from server.stream.encoder_tuning import open_vp8_codec

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def rendered_frames():
    from predictor.pose import Pose
    from server.render.renderer import Renderer
    from server.render.view import View

    renderer = Renderer(assets.default_asset_path())
    try:
        view = View.mono(640, 480)
        return [
            renderer.render(Pose(0.0, [0, 1.6, 0], [0, 0, 0, 1]), view, t_s=n / 30, frame_number=n)
            for n in range(1, 91)
        ]
    finally:
        renderer.close()


def failed_tags(frames, noise_sensitivity: int) -> list[int]:
    enc = open_vp8_codec(640, 480, 2_500_000, noise_sensitivity)
    dec = av.CodecContext.create("libvpx", "r")
    failed = []
    for n, rgb in enumerate(frames, 1):
        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24").reformat(format="yuv420p")
        frame.pts, frame.time_base = n, fractions.Fraction(1, 30)
        for packet in enc.encode(frame):
            for out in dec.decode(packet):
                if frametag.decode(out.to_ndarray(format="rgb24")) != n:
                    failed.append(n)
    return failed


def test_tags_decode_with_the_denoiser_off_and_not_with_aiortcs_setting(rendered_frames):
    assert failed_tags(rendered_frames, noise_sensitivity=0) == []
    # aiortc 1.16's own setting: if this starts passing, the tuning may no longer be needed
    assert failed_tags(rendered_frames, noise_sensitivity=4), "aiortc's denoiser no longer breaks tags"
