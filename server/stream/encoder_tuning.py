"""Encoder settings for rendered frames: VP8 without the denoiser, H.264 with a bounded frame size.

aiortc's Vp8Encoder opens libvpx with ``noise-sensitivity=4`` (the temporal denoiser, meant for camera
noise) and ``static-thresh=1``. On rendered frames, which have no noise, the denoiser smears small changes in
otherwise static blocks, and the in-band frame tag (docs/frametag.md) then fails to decode on some frames.
:func:`open_vp8_codec` opens libvpx with the same options except the denoiser off
(tests/server/stream/test_encoder_tuning.py keeps aiortc's own settings as the failing reference; the counts are in
docs/measurements.md).

H.264 (libx264): aiortc opens it in average-bitrate mode with no VBV, so a frame may be any size. Rendered
content is often still, the P frames then cost next to nothing and the rate control spends what is left on the
next key frame: a key frame asked for by a PLI was 97 kB at a 700 kbit/s target (912 x 296, still content; 46 bytes
a P frame). Sent at once, such a frame overflows a bottleneck's queue (a 3 Mbit/s link with a 50 ms queue holds
19 kB), its packets are lost, the receiver asks again, and the stream stalls in key frames (benchmarks/network.py's
3 Mbit/s cap: 2 s freezes, 10 Mbit/s bursts). :func:`open_x264_codec` opens libx264 with x264's VBV on, as
low-latency streaming runs it (``maxrate`` = the target, ``bufsize`` = :data:`H264_VBV_S` of it): the same key
frame (at 0.1 s) is 6 kB and the average rate the same (tests/server/stream/test_encoder_tuning.py). aiortc opens
libx264 at a fixed 30 frames a second, and x264's rate control spends ``bitrate / 30`` a frame, so a 60 fps stream
sent 1.74x its target; :func:`frame_rate` gives the stream's real rate from its timestamps instead.

:func:`recipe` hands these to the RTC seam's one encoder factory (server/rtc/encoders.py), which opens each
stream's context with them (server/stream/hwaccel.py adds NVENC when it chooses it). Both codecs take the render
worker's frames as they come (server/render/worker.py): ``yuv420p`` when the renderer converted on the GPU, else
``rgba`` (or a test renderer's ``rgb24``), which :func:`yuv420p_frame` converts, on the encoder's thread."""

from __future__ import annotations

import fractions
import multiprocessing
from collections.abc import Callable, Sequence
from typing import Any

import av
from aiortc.codecs import h264, vpx

from server.rtc.encoders import EncoderRecipe, TunedH264Encoder, TunedVp8Encoder


def yuv420p_frame(frame: av.VideoFrame) -> av.VideoFrame:
    """``frame`` as the encoders take it: ``yuv420p`` (converted by swscale, BT.601 video range, when it is another
    format), with its timestamp (``pts``, ``time_base``) kept. swscale runs without the GIL."""
    if frame.format.name == "yuv420p":
        return frame
    out = frame.reformat(format="yuv420p")
    out.pts, out.time_base = frame.pts, frame.time_base
    return out


def vp8_options(bitrate_bps: int, noise_sensitivity: int = 0) -> dict[str, str]:
    """aiortc's libvpx options (aiortc/codecs/vpx.py), with the denoiser setting as given."""
    return {
        "bufsize": str(bitrate_bps),
        "cpu-used": "-6",
        "deadline": "realtime",
        "lag-in-frames": "0",
        "minrate": str(bitrate_bps),
        "maxrate": str(bitrate_bps),
        "noise-sensitivity": str(noise_sensitivity),
        "overshoot-pct": "15",
        "partitions": "0",
        "static-thresh": "1",
        "undershoot-pct": "100",
    }


def open_vp8_codec(width: int, height: int, bitrate_bps: int, noise_sensitivity: int = 0) -> Any:
    """A libvpx encoder context configured as aiortc's (GOP, quantiser range, threads), denoiser as given."""
    codec = av.CodecContext.create("libvpx", "w")
    codec.width = width
    codec.height = height
    codec.bit_rate = bitrate_bps
    codec.pix_fmt = "yuv420p"
    codec.gop_size = 3000
    codec.qmin = 2
    codec.qmax = 56
    codec.options = vp8_options(bitrate_bps, noise_sensitivity)
    codec.thread_count = vpx.number_of_threads(width * height, multiprocessing.cpu_count())
    return codec


def must_reopen(codec: Any, frame: av.VideoFrame, target_bps: int, fps: int | None = None) -> bool:
    """Whether an open encoder context no longer fits: another frame size, the target bitrate moved by over 10 %
    (aiortc's own condition), or (``fps`` given) the frame rate moved by over 10 %."""
    return (
        frame.width != codec.width
        or frame.height != codec.height
        or abs(target_bps - codec.bit_rate) / codec.bit_rate > 0.1
        or (fps is not None and abs(fps - float(codec.framerate)) / float(codec.framerate) > 0.1)
    )


#: x264's speed preset. aiortc sets none, so x264 ran its default ("medium"), the largest single cost of a 72 fps
#: stream on a 2-core box; "superfast", the software-encoding default of game streaming (Sunshine), costs a fifth
#: of it for a little less picture at the same bitrate (docs/measurements.md, "x264's preset")
X264_PRESET = "superfast"

#: x264's VBV buffer, in seconds of the target bitrate: a frame (a key frame too) is at most about this much of it
H264_VBV_S = 0.05


def x264_options(bitrate_bps: int) -> dict[str, str]:
    """aiortc 1.17's libx264 options (aiortc/codecs/h264.py) with the VBV on, at :data:`X264_PRESET`."""
    return {
        "preset": X264_PRESET,
        "level": "31",
        "tune": "zerolatency",
        "maxrate": str(bitrate_bps),
        "bufsize": str(max(int(bitrate_bps * H264_VBV_S), 1)),
    }


def open_x264_codec(width: int, height: int, bitrate_bps: int, fps: int = h264.MAX_FRAME_RATE) -> Any:
    """A libx264 encoder context configured as aiortc's (Baseline, zerolatency) at ``fps`` frames a second (aiortc
    always says 30) with :func:`x264_options`."""
    codec = av.CodecContext.create("libx264", "w")
    codec.width = width
    codec.height = height
    codec.bit_rate = bitrate_bps
    codec.pix_fmt = "yuv420p"
    codec.framerate = fractions.Fraction(fps, 1)
    codec.time_base = fractions.Fraction(1, fps)
    codec.options = x264_options(bitrate_bps)
    codec.profile = "Baseline"
    return codec


#: frames whose spacing gives the stream's frame rate
RATE_FRAMES = 8


def frame_rate(times_s: Sequence[float]) -> int:
    """The stream's frame rate (frames/s): the median spacing of its latest frames' timestamps (s); aiortc's 30 until
    there are more than :data:`RATE_FRAMES`."""
    t = list(times_s)
    if len(t) <= RATE_FRAMES:
        return h264.MAX_FRAME_RATE
    gaps = sorted(b - a for a, b in zip(t, t[1:], strict=False))
    gap = gaps[len(gaps) // 2]
    return max(1, min(240, round(1.0 / gap))) if gap > 0 else h264.MAX_FRAME_RATE


def recipe(h264_hardware: tuple[str, Callable[[int, int, int, int], Any]] | None = None) -> EncoderRecipe:
    """The RTC seam's encoder recipe with this module's settings; ``h264_hardware``: (PyAV name, opener) of a
    hardware H.264 encoder (server/stream/hwaccel.py), None for libx264."""
    return EncoderRecipe(
        prepare=yuv420p_frame,
        must_reopen=must_reopen,
        open_vp8=open_vp8_codec,
        open_h264=open_x264_codec,
        frame_rate=frame_rate,
        rate_frames=RATE_FRAMES,
        h264_hardware=h264_hardware,
    )


def rendered_content_vp8_encoder() -> TunedVp8Encoder:
    """aiortc's VP8 encoder with libvpx's temporal denoiser off (what the factory makes for video/VP8)."""
    return TunedVp8Encoder(recipe())


def low_latency_h264_encoder() -> TunedH264Encoder:
    """aiortc's H.264 encoder with x264's VBV at the stream's frame rate (what the factory makes for video/H264
    on the CPU path)."""
    return TunedH264Encoder(recipe())
