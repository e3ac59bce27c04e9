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


def _h264_sizes(encoder, frame_rgb, n: int, keyframes: tuple[int, ...]) -> list[int]:
    sizes = []
    for i in range(n):
        frame = av.VideoFrame.from_ndarray(frame_rgb, format="rgb24")
        frame.pts, frame.time_base = i * 3000, fractions.Fraction(1, 90000)
        payloads, _ = encoder.encode(frame, force_keyframe=i in keyframes)
        sizes.append(sum(len(p) for p in payloads))
    return sizes


def test_h264_key_frames_on_still_content_stay_near_the_target(rendered_frames):
    """A still rendered frame, a key frame asked for after 45 frames (as a PLI does), 700 kbit/s: aiortc's own
    libx264 settings (no VBV, the reference) put the bits saved on the still P frames into that key frame; ours
    keep it within a few frames' share of the target, at about the same average rate."""
    from aiortc.codecs.h264 import H264Encoder

    from server.stream.encoder_tuning import H264_VBV_S
    from server.stream.encoder_tuning import low_latency_h264_encoder as LowLatencyH264Encoder  # noqa: N813

    still = rendered_frames[0]
    target = 700_000
    sizes = {}
    for name, cls in (("aiortc", H264Encoder), ("ours", LowLatencyH264Encoder)):
        enc = cls()
        enc.target_bitrate = target
        sizes[name] = _h264_sizes(enc, still, 90, keyframes=(45,))
    vbv_bytes = target * H264_VBV_S / 8
    assert sizes["ours"][45] <= 1.5 * vbv_bytes, sizes["ours"][45]
    assert sizes["aiortc"][45] >= 2 * sizes["ours"][45], (sizes["aiortc"][45], sizes["ours"][45])
    # the rate over the second half (key frame included) stays at or under the target
    rate = sum(sizes["ours"][45:]) * 8 / (45 / 30)
    assert rate <= 1.2 * target, rate


def _moving(i: int, h: int = 352, w: int = 1104):
    import numpy as np

    yy, xx = np.mgrid[0:h, 0:w]
    a = ((np.sin(xx / 17 + i / 3) + np.cos(yy / 11 - i / 7)) * 60 + 128).clip(0, 255).astype(np.uint8)
    return np.stack([a, a, a], 2)


def test_h264_sends_its_target_at_60_fps_too():
    """aiortc opens libx264 at 30 fps whatever the stream's rate: at 60 fps its rate control sent 1.74x the
    target. Ours reads the rate from the frames' timestamps (the reference is aiortc's own encoder)."""
    from aiortc.codecs.h264 import H264Encoder

    from server.stream.encoder_tuning import low_latency_h264_encoder as LowLatencyH264Encoder  # noqa: N813

    frames = [_moving(i) for i in range(180)]
    rates = {}
    for name, cls in (("aiortc", H264Encoder), ("ours", LowLatencyH264Encoder)):
        enc = cls()
        enc.target_bitrate = 1_000_000
        total = 0
        for i, rgb in enumerate(frames):
            frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
            frame.pts, frame.time_base = i * 1500, fractions.Fraction(1, 90000)  # 60 fps
            payloads, _ = enc.encode(frame)
            if i >= 60:
                total += sum(len(p) for p in payloads)
        rates[name] = total * 8 / 2.0
        if name == "ours":
            assert enc.frame_rate() == 60
    assert rates["aiortc"] > 1.4e6, rates  # the reference's error, as measured
    assert 0.7e6 <= rates["ours"] <= 1.15e6, rates


@pytest.mark.parametrize("fps", [30, 60, 72])
def test_vp8_sends_its_target_at_any_frame_rate(fps: int):
    """libvpx, unlike aiortc's libx264, budgets each frame by the spacing of its timestamps (it is opened
    without a frame rate), so VP8 needs no rate of its own: measured 1.01-1.02x the target at 30, 60 and 72 fps."""
    from server.stream.encoder_tuning import rendered_content_vp8_encoder as RenderedContentVp8Encoder  # noqa: N813

    enc = RenderedContentVp8Encoder()
    enc.target_bitrate = 1_000_000
    total, n = 0, 3 * fps
    for i in range(n):
        frame = av.VideoFrame.from_ndarray(_moving(i), format="rgb24")
        frame.pts, frame.time_base = i * (90000 // fps), fractions.Fraction(1, 90000)
        payloads, _ = enc.encode(frame)
        if i >= fps:  # after a second
            total += sum(len(p) for p in payloads)
    rate = total * 8 / 2.0
    assert 0.8e6 <= rate <= 1.2e6, rate


def _h264_lumas(stream: list[tuple[list[bytes], int]]) -> list:
    """The luma planes (H, W) uint8 of an H.264 encoder's (payloads, timestamp) list, decoded in order."""
    import numpy as np
    from aiortc.codecs.h264 import H264PayloadDescriptor

    dec = av.CodecContext.create("h264", "r")
    lumas = []
    for payloads, _ in stream:
        data = b"".join(H264PayloadDescriptor.parse(p)[1] for p in payloads)
        for out in dec.decode(av.Packet(data)):
            y = out.planes[0]
            lumas.append(np.frombuffer(y, np.uint8).reshape(-1, y.line_size)[:, : out.width])
    return lumas


def _encode_twenty(cls, frames, convert_first: bool) -> list[tuple[list[bytes], int]]:
    from server.stream.encoder_tuning import yuv420p_frame

    enc = cls()
    enc.target_bitrate = 1_500_000
    if hasattr(enc, "picture_id"):
        enc.picture_id = 0  # aiortc's VP8 encoder starts it at random
    out = []
    for i, rgb in enumerate(frames[:20]):
        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
        frame.pts, frame.time_base = i * 3000, fractions.Fraction(1, 90000)
        if convert_first:
            frame = yuv420p_frame(frame)
            assert (frame.pts, frame.time_base, frame.format.name) == (
                i * 3000,
                fractions.Fraction(1, 90000),
                "yuv420p",
            )
        out.append(enc.encode(frame, force_keyframe=i == 10))
    return out


def test_vp8_encodes_the_render_workers_rgb_frames_as_swscales(rendered_frames):
    """The render worker hands over RGB frames on the CPU path (server/render/worker.py) and the encoder converts
    them on its own thread: the same bitstream, timestamps included, as encoding swscale's yuv420p frames."""
    from server.stream.encoder_tuning import rendered_content_vp8_encoder as RenderedContentVp8Encoder  # noqa: N813

    given_rgb = _encode_twenty(RenderedContentVp8Encoder, rendered_frames, convert_first=False)
    assert given_rgb == _encode_twenty(RenderedContentVp8Encoder, rendered_frames, convert_first=True)


def test_h264_encodes_the_render_workers_rgb_frames(rendered_frames):
    """As for VP8 (x264's threads make its bitstream differ from run to run, so by the decoded pictures): every
    RGB frame given is encoded at its timestamp, its tag decodes, and the picture is swscale's (PSNR against the
    swscale frame encoded the same way > 40 dB)."""
    import numpy as np

    from server.stream.encoder_tuning import low_latency_h264_encoder as LowLatencyH264Encoder  # noqa: N813

    given_rgb = _encode_twenty(LowLatencyH264Encoder, rendered_frames, convert_first=False)
    swscale = _encode_twenty(LowLatencyH264Encoder, rendered_frames, convert_first=True)
    assert [ts for _, ts in given_rgb] == [ts for _, ts in swscale]
    a = [y.astype(float) for y in _h264_lumas(given_rgb)]
    b = [y.astype(float) for y in _h264_lumas(swscale)]
    assert len(a) == len(b) == 20
    for n, (ya, yb) in enumerate(zip(a, b, strict=True), 1):
        assert frametag.decode_luma(ya.astype(np.uint8), 640, 480) == n
        mse = float(np.mean((ya - yb) ** 2))
        assert mse == 0 or 10 * np.log10(255**2 / mse) > 40, (n, mse)


def test_frame_tags_survive_h264_at_its_fast_preset_and_a_low_bitrate(rendered_frames):
    """x264 runs at X264_PRESET (faster, a little less picture for the bits than its default): the in-band frame
    tag still decodes on the frames of the moving demo at 400 kbit/s (all but at most one)."""
    from server.stream.encoder_tuning import low_latency_h264_encoder as LowLatencyH264Encoder  # noqa: N813

    enc = LowLatencyH264Encoder()
    enc.target_bitrate = 400_000
    stream = []
    for i, rgb in enumerate(rendered_frames):
        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
        frame.pts, frame.time_base = i * 3000, fractions.Fraction(1, 90000)
        stream.append(enc.encode(frame))
    decoded = [frametag.decode_luma(y, y.shape[1], y.shape[0]) for y in _h264_lumas(stream)]
    # x264's threads make each run differ: once in a loaded suite (a7c0432) the frame after the first was encoded
    # with the tag's blocks skipped at this rate and read as the frame before it; one such frame is tolerated
    wrong = [(n, got) for n, got in enumerate(decoded, 1) if got != n]
    assert len(decoded) == len(rendered_frames) and len(wrong) <= 1, wrong
