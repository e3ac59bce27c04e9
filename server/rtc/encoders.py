"""The one encoder factory: aiortc's sender asks it (its ``get_encoder``) for each stream's encoder.

It owns what used to be three stacked rewrites of ``aiortc.rtcrtpsender.get_encoder``: the codec choice (VP8, H.264,
aiortc's own for anything else), the tuning (how each codec context is opened, given by server/stream as an
:class:`EncoderRecipe`), the hardware selection (NVENC for H.264, with libx264 as its fallback) and the rate control
(every encoder it makes records the receiver's REMB and takes the session controller's target instead,
:func:`set_target`). Also the process-wide bitrate range (aiortc's codec modules' ``MIN/DEFAULT/MAX_BITRATE``).

The encoders subclass aiortc's and use its private ``_encode_frame`` / ``_split_bitstream`` and the ``codec`` /
``buffer_data`` / ``buffer_pts`` attributes: opening the codec context before aiortc's own check makes aiortc keep
it (the same size and >10 % bitrate condition aiortc re-opens on)."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from typing import Any

import av
from aiortc.codecs import h264, vpx

from server.rtc import names, nvenc_sessions

LOG = logging.getLogger("vvcast.rtc")
_H264, _VPX = "aiortc.codecs.h264", "aiortc.codecs.vpx"
_BITRATE_NAMES = ("MIN_BITRATE", "DEFAULT_BITRATE", "MAX_BITRATE")
names.register(
    names.attribute(names.ENCODER_TUNING, "aiortc.rtcrtpsender", "get_encoder"),
    names.function(names.ENCODER_TUNING, "aiortc.codecs", "get_encoder", ("codec",)),
    names.function(names.ENCODER_TUNING, _VPX, "Vp8Encoder.encode", ("self", "frame", "force_keyframe")),
    names.instance_has(names.ENCODER_TUNING, _VPX, "Vp8Encoder", "codec"),
    names.function(names.ENCODER_TUNING, _H264, "H264Encoder.encode", ("self", "frame", "force_keyframe")),
    names.function(names.ENCODER_TUNING, _H264, "H264Encoder._encode_frame", ("self", "frame", "force_keyframe")),
    names.function(names.ENCODER_TUNING, _H264, "H264Encoder._split_bitstream", ("buf",)),
    names.instance_has(names.ENCODER_TUNING, _H264, "H264Encoder", "codec"),
    names.instance_has(names.ENCODER_TUNING, _H264, "H264Encoder", "buffer_data"),
    names.instance_has(names.ENCODER_TUNING, _H264, "H264Encoder", "buffer_pts"),
    *(names.attribute(names.BITRATE_RANGE, m, c) for m in (_VPX, _H264) for c in _BITRATE_NAMES),
    names.settable_property(names.BITRATE_CONTROL, _VPX, "Vp8Encoder.target_bitrate"),
    names.settable_property(names.BITRATE_CONTROL, _H264, "H264Encoder.target_bitrate"),
)
#: what a hardware encoder's open or encode raises when it cannot go on (then the stream falls back to libx264)
HARDWARE_ERRORS: tuple[type[BaseException], ...] = (av.FFmpegError, OSError, ValueError)


@dataclass(frozen=True)
class EncoderRecipe:
    """How the factory's encoders open and feed their codec contexts (server/stream/encoder_tuning.py and
    hwaccel.py give them). Sizes in pixels, bitrates in bit/s, frame rates in frames/s.

    prepare: the frame as the codec takes it (yuv420p). must_reopen(codec, frame, bitrate, fps or None): whether an
    open context no longer fits. open_vp8(width, height, bitrate) and open_h264(width, height, bitrate, fps): a
    configured context (libvpx, libx264). frame_rate(timestamps_s): the stream's rate from its latest
    ``rate_frames + 1`` frame timestamps. h264_hardware: PyAV's name and opener for a hardware H.264 encoder (an
    opened context), or None for libx264."""

    prepare: Callable[[av.VideoFrame], av.VideoFrame]
    must_reopen: Callable[[Any, av.VideoFrame, int, int | None], bool]
    open_vp8: Callable[[int, int, int], Any]
    open_h264: Callable[[int, int, int, int], Any]
    frame_rate: Callable[[Sequence[float]], int]
    rate_frames: int
    h264_hardware: tuple[str, Callable[[int, int, int, int], Any]] | None = None


def _controlled(base: type) -> type:
    """``base`` (an aiortc encoder) whose ``target_bitrate`` setter (aiortc's sender calls it with each REMB)
    records the value in ``vvcast_remb_bps`` and applies it only until :func:`set_target` gave one."""
    prop = base.__dict__.get("target_bitrate")
    if not isinstance(prop, property) or prop.fget is None or prop.fset is None:
        return type(f"Controlled{base.__name__}", (base,), {})
    get, put = prop.fget, prop.fset

    def fset(self: Any, bps: int) -> None:
        self.vvcast_remb_bps = int(bps)
        if self.vvcast_target_bps is None:
            put(self, bps)

    def vvcast_set_target(self: Any, bps: int) -> None:
        self.vvcast_target_bps = int(bps)
        put(self, int(bps))

    body = {
        "vvcast_remb_bps": None,
        "vvcast_target_bps": None,
        "target_bitrate": property(get, fset),
        "vvcast_set_target": vvcast_set_target,
    }
    return type(f"Controlled{base.__name__}", (base,), body)


ControlledVp8Encoder: type = _controlled(vpx.Vp8Encoder)
ControlledH264Encoder: type = _controlled(h264.H264Encoder)


class TunedVp8Encoder(ControlledVp8Encoder):  # type: ignore[misc, valid-type]
    """aiortc's VP8 encoder with the recipe's libvpx context."""

    def __init__(self, recipe: EncoderRecipe) -> None:
        super().__init__()
        self.recipe = recipe

    def encode(self, frame: av.VideoFrame, force_keyframe: bool = False) -> tuple[list[bytes], int]:
        frame = self.recipe.prepare(frame)
        codec = self.codec
        if codec is None or self.recipe.must_reopen(codec, frame, self.target_bitrate, None):
            self.codec = self.recipe.open_vp8(frame.width, frame.height, self.target_bitrate)
        return super().encode(frame, force_keyframe)


class TunedH264Encoder(ControlledH264Encoder):  # type: ignore[misc, valid-type]
    """aiortc's H.264 encoder with the recipe's libx264 context, told the stream's real frame rate (aiortc always
    says 30): the rate is taken from the latest frames' timestamps, and the context re-opens when it moves."""

    def __init__(self, recipe: EncoderRecipe) -> None:
        super().__init__()
        self.recipe = recipe
        self._times_s: list[float] = []

    def frame_rate(self) -> int:
        """The stream's frame rate (frames/s) from its recent timestamps."""
        return self.recipe.frame_rate(self._times_s)

    def observe(self, frame: av.VideoFrame) -> int:
        """Note ``frame``'s timestamp; the stream's frame rate now (:meth:`frame_rate`)."""
        if frame.pts is not None and frame.time_base is not None:
            self._times_s.append(float(frame.pts * frame.time_base))
            del self._times_s[: -self.recipe.rate_frames - 1]
        return self.frame_rate()

    def encode(self, frame: av.VideoFrame, force_keyframe: bool = False) -> tuple[list[bytes], int]:
        return super().encode(self.recipe.prepare(frame), force_keyframe)

    def _reset_bitstream(self) -> None:
        self.buffer_data = b""
        self.buffer_pts = None

    def _encode_frame(self, frame: av.VideoFrame, force_keyframe: bool) -> Iterator[bytes]:
        fps = self.observe(frame)
        codec = self.codec
        if codec is None or self.recipe.must_reopen(codec, frame, self.target_bitrate, fps):
            self._reset_bitstream()
            self.codec = self.recipe.open_h264(frame.width, frame.height, self.target_bitrate, fps)
            nvenc_sessions.SESSIONS.use_x264(self)
        yield from super()._encode_frame(frame, force_keyframe)


class HardwareH264Encoder(TunedH264Encoder):
    """aiortc's H.264 encoder (packetisation, bitrate, key frames) with the recipe's hardware encoder (NVENC).
    When it cannot open or fails (the driver's limit on concurrent sessions, a lost GPU), this stream falls back
    to the libx264 context for good; ``codec_name`` says which is in use."""

    def __init__(self, recipe: EncoderRecipe) -> None:
        super().__init__(recipe)
        assert recipe.h264_hardware is not None
        self.codec_name, self._open_hardware = recipe.h264_hardware

    def _encode_frame(self, frame: av.VideoFrame, force_keyframe: bool) -> Iterator[bytes]:
        if self._open_hardware is not None and not nvenc_sessions.SESSIONS.take_nvenc(self):
            LOG.warning(
                "%s: all %d session(s) of this process in use (--nvenc-sessions); this stream encodes with libx264",
                self.codec_name,
                nvenc_sessions.SESSIONS.limit,
            )
            self.codec_name, self._open_hardware = "libx264", None
        if self._open_hardware is None:
            yield from super()._encode_frame(frame, force_keyframe)
            return
        fps = self.observe(frame)
        if self.codec and self.recipe.must_reopen(self.codec, frame, self.target_bitrate, fps):
            self._reset_bitstream()
            self.codec = None
        frame.pict_type = av.video.frame.PictureType.I if force_keyframe else av.video.frame.PictureType.NONE
        try:
            if self.codec is None:
                self.codec = self._open_hardware(frame.width, frame.height, self.target_bitrate, fps)
            data = b"".join(bytes(packet) for packet in self.codec.encode(frame))
        except HARDWARE_ERRORS as exc:
            LOG.warning("%s failed (%s); this stream continues with libx264", self.codec_name, exc)
            self.codec_name, self._open_hardware = "libx264", None
            nvenc_sessions.SESSIONS.use_x264(self)
            self.codec = None
            yield from super()._encode_frame(frame, True)
            return
        if data:
            yield from self._split_bitstream(data)


@dataclass
class EncoderFactory:
    """aiortc's ``get_encoder(codec)`` for the sender: the recipe's encoders for VP8 and H.264 (aiortc's own,
    rate-controlled, where the tuning is switched off), aiortc's own for any other codec."""

    recipe: EncoderRecipe | None = None
    tuned: bool = True

    def __call__(self, codec: Any) -> Any:
        import aiortc.codecs

        mime = codec.mimeType.lower()
        recipe = self.recipe
        if mime == "video/vp8":
            return TunedVp8Encoder(recipe) if self.tuned and recipe else ControlledVp8Encoder()
        if mime == "video/h264":
            if not self.tuned or recipe is None:
                return ControlledH264Encoder()
            return HardwareH264Encoder(recipe) if recipe.h264_hardware else TunedH264Encoder(recipe)
        return aiortc.codecs.get_encoder(codec)


_FACTORY = EncoderFactory()


def install_encoders(recipe: EncoderRecipe, *, keep_hardware: bool = False) -> EncoderFactory:
    """Make the factory aiortc's sender's ``get_encoder`` (again, if something replaced it) with ``recipe``;
    ``keep_hardware``: keep the hardware H.264 encoder chosen before (the recipe's own when none was). Returns the
    factory. Process-wide; the tuning is switched off when its names are missing (:func:`names.require`)."""
    import aiortc.rtcrtpsender

    installed = _FACTORY.recipe
    if keep_hardware and installed is not None and installed.h264_hardware is not None:
        recipe = replace(recipe, h264_hardware=installed.h264_hardware)
    _FACTORY.tuned = names.require(names.ENCODER_TUNING)
    _FACTORY.recipe = recipe
    aiortc.rtcrtpsender.get_encoder = _FACTORY
    return _FACTORY


def installed_factory() -> EncoderFactory | None:
    """The factory when it is aiortc's sender's ``get_encoder`` now, else None."""
    import aiortc.rtcrtpsender

    return _FACTORY if aiortc.rtcrtpsender.get_encoder is _FACTORY else None


def h264_encoder_name() -> str:
    """The PyAV encoder the factory's H.264 streams start with: the hardware one's name, else ``libx264``."""
    hardware = _FACTORY.recipe.h264_hardware if _FACTORY.recipe else None
    return hardware[0] if hardware else "libx264"


def implementation(encoder: Any) -> str | None:
    """What a sender's ``encoder`` encodes with now, as ``stats.quality.encoder`` says it: ``"nvenc"`` or
    ``"x264"`` for H.264 (``"x264"`` too once an NVENC stream fell back, or when NVENC's session limit was reached),
    ``"vp8"``; None before the sender made its encoder (or for a codec the factory does not make)."""
    if isinstance(encoder, h264.H264Encoder):
        name = getattr(encoder, "codec_name", "libx264")
        return nvenc_sessions.NVENC_LABEL if name != "libx264" else nvenc_sessions.X264_LABEL
    if isinstance(encoder, vpx.Vp8Encoder):
        return "vp8"
    return None


def set_bitrate_range(min_bps: int, default_bps: int, max_bps: int) -> bool:
    """Where aiortc's VP8 and H.264 encoders start (``default_bps``) and clamp every later target; they read these
    module constants at each use. False when the protection is switched off."""
    if not names.require(names.BITRATE_RANGE):
        return False
    for module in (vpx, h264):
        module.MIN_BITRATE, module.DEFAULT_BITRATE, module.MAX_BITRATE = min_bps, default_bps, max_bps
    return True


def set_target(encoder: Any, bps: int) -> bool:
    """Make a factory-made ``encoder`` aim at ``bps`` (clamped by the range); False when it cannot be controlled
    (none yet, not the factory's, or the protection switched off)."""
    setter = getattr(encoder, "vvcast_set_target", None)
    if setter is None or not names.require(names.BITRATE_CONTROL):
        return False
    setter(int(bps))
    return True


def remb_bps(encoder: Any) -> int | None:
    """The receiver's latest REMB estimate (bit/s) as a factory-made ``encoder`` heard it, or None."""
    return getattr(encoder, "vvcast_remb_bps", None)
