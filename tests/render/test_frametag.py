"""The frame tag survives real lossy video coding (VP8, H.264 via PyAV) at aiortc-like bitrates."""

from __future__ import annotations

import fractions

import av
import numpy as np
import pytest

from server.protocol import frametag


def _busy_frames(width: int, height: int, n: int, seed: int = 7) -> list[np.ndarray]:
    """Frames with moving high-contrast content right up to the tag strip (hard for the encoder)."""
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 256, size=(height // 8, width // 8, 3), dtype=np.uint8)
    base = np.repeat(np.repeat(base, 8, axis=0), 8, axis=1)
    frames = []
    for i in range(n):
        frame = np.roll(base, shift=(3 * i, 5 * i), axis=(0, 1)).copy()
        frametag.stamp(frame, 1 + i * 9973)  # numbers far apart: many bits flip from frame to frame
        frames.append(frame)
    return frames


def _luma_tag(frame: av.VideoFrame) -> int | None:
    """The tag as the fake headset reads it: from the decoded frame's luma plane (padded rows), no RGB."""
    plane = frame.planes[0]
    y = np.frombuffer(plane, np.uint8).reshape(-1, plane.line_size)
    return frametag.decode_luma(y, frame.width, frame.height)


def _roundtrip(
    frames: list[np.ndarray], codec: str, bit_rate: int, fps: int = 30, luma_tags: list | None = None
) -> list[np.ndarray]:
    h, w = frames[0].shape[:2]
    enc = av.CodecContext.create(codec, "w")
    enc.width, enc.height, enc.pix_fmt = w, h, "yuv420p"
    enc.time_base = fractions.Fraction(1, fps)
    enc.framerate = fractions.Fraction(fps, 1)
    enc.bit_rate = bit_rate
    if codec == "libx264":
        enc.options = {"preset": "ultrafast", "tune": "zerolatency"}
    else:
        enc.options = {"deadline": "realtime", "cpu-used": "8", "lag-in-frames": "0"}
    packets = []
    for i, arr in enumerate(frames):
        vf = av.VideoFrame.from_ndarray(arr, format="rgb24").reformat(format="yuv420p")
        vf.pts = i
        packets.extend(enc.encode(vf))
    packets.extend(enc.encode(None))
    dec = av.CodecContext.create("h264" if codec == "libx264" else "vp8", "r")
    out = []
    for p in [*packets, None]:
        for f in dec.decode(p):
            out.append(f.to_ndarray(format="rgb24"))
            if luma_tags is not None:
                luma_tags.append(_luma_tag(f))
    return out


def test_crc8_check_value() -> None:
    assert frametag.crc8(b"123456789") == 0xF4


@pytest.mark.parametrize(("height", "side"), [(480, 8), (720, 12), (1080, 18), (1260, 22), (240, 8)])
def test_block_side(height: int, side: int) -> None:
    assert frametag.block_side_px(height) == side


def test_worked_examples_from_the_doc() -> None:
    frame = np.zeros((480, 640, 3), np.uint8)
    frametag.stamp(frame, 1000)
    bits = "".join("1" if frame[4, i * 8 + 4, 0] == 255 else "0" for i in range(32))
    assert bits == "00000000000000111110100010101001"
    assert frametag.decode(frame) == 1000


def test_wraps_mod_2_24_and_rejects_corruption() -> None:
    frame = np.zeros((720, 1280, 3), np.uint8)
    frametag.stamp(frame, (1 << 24) + 5)
    assert frametag.decode(frame) == 5
    frame[:12, 31 * 12 : 32 * 12] = 255 - frame[:12, 31 * 12 : 32 * 12]  # flip the CRC's last bit
    assert frametag.decode(frame) is None


def test_too_small_frame() -> None:
    with pytest.raises(ValueError, match="too small"):
        frametag.stamp(np.zeros((100, 200, 3), np.uint8), 1)
    assert frametag.decode(np.zeros((100, 200, 3), np.uint8)) is None


@pytest.mark.parametrize(
    ("codec", "bit_rate", "width", "height"),
    [
        ("libvpx", 300_000, 640, 480),
        ("libx264", 1_000_000, 640, 480),
        ("libvpx", 500_000, 1280, 720),
        ("libx264", 3_000_000, 1280, 720),
    ],
)
def test_survives_lossy_coding(codec: str, bit_rate: int, width: int, height: int) -> None:
    frames = _busy_frames(width, height, 45)
    luma_tags: list[int | None] = []
    decoded = _roundtrip(frames, codec, bit_rate, luma_tags=luma_tags)
    assert len(decoded) == len(frames)
    # the coding really was lossy: the busy content below the strip came back visibly changed
    pairs = zip(frames, decoded, strict=True)
    err = np.mean([np.abs(a[32:].astype(int) - b[32:].astype(int)).mean() for a, b in pairs])
    assert err > 5.0
    got = [frametag.decode(f) for f in decoded]
    assert got == [1 + i * 9973 for i in range(len(frames))]
    assert luma_tags == got  # read from the luma plane alone, as the fake headset does


def test_stamp_in_yuv_planes_is_what_swscale_makes_of_the_rgb_stamp() -> None:
    """stamp_yuv420 (the GPU conversion path) writes the code values swscale gives a stamped RGB frame (BT.601 video
    range: white 235, black 16, chroma 128), into padded planes, and decode_luma reads them back."""
    rng = np.random.default_rng(3)
    width, height = 776, 414
    rgb = rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8)
    frametag.stamp(rgb, 4242)
    sws = av.VideoFrame.from_ndarray(rgb, format="rgb24").reformat(format="yuv420p")
    frame = av.VideoFrame(width, height, "yuv420p")
    planes = tuple(np.frombuffer(p, np.uint8).reshape(p.height, p.line_size) for p in frame.planes)
    assert planes[0].shape[1] > width  # PyAV pads the rows: the stamp must respect the stride
    frametag.stamp_yuv420(planes, width, height, 4242)
    b = frametag.block_side_px(height)
    for k, (ours, theirs) in enumerate(zip(planes, sws.planes, strict=True)):
        # luma exactly; chroma inside the strip (swscale's chroma filter reaches one sample past the 2x2 blocks)
        rows, cols = (b, frametag.N_BLOCKS * b) if k == 0 else (b // 2 - 1, frametag.N_BLOCKS * b // 2 - 1)
        ref = np.frombuffer(theirs, np.uint8).reshape(theirs.height, theirs.line_size)
        assert np.array_equal(ours[:rows, :cols], ref[:rows, :cols]), k
    assert frametag.decode_luma(planes[0], width, height) == 4242
    assert _luma_tag(sws) == 4242
    # full-range luma (0..255) is read as such when told
    luma = (rgb.astype(np.float32) @ np.array([0.299, 0.587, 0.114], dtype=np.float32)).round().astype(np.uint8)
    assert frametag.decode_luma(luma, width, height, video_range=False) == 4242
    # too small, or a plane that does not hold the size given: no tag, no exception
    assert frametag.decode_luma(planes[0][:, :100], width, height) is None
    assert frametag.decode_luma(np.zeros((8, 200), np.uint8), 200, 8) is None
    with pytest.raises(ValueError, match="too small"):
        frametag.stamp_yuv420(planes, 200, 8, 1)
