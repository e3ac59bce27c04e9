"""The video encoders' target bitrate.

aiortc 1.16's VP8 and H.264 encoders start at their module's ``DEFAULT_BITRATE`` and clamp every later target
(the receiver's REMB estimate) into ``[MIN_BITRATE, MAX_BITRATE]`` (aiortc/codecs/vpx.py, h264.py: VP8
0.25-1.5 Mbit/s starting at 0.5, H.264 0.5-3 Mbit/s starting at 1), which looks blocky at 640x480. The
encoders read these module constants each time, so :func:`configure_bitrate` sets them once at start-up
(process-wide, like the encoder choice): start at ``target_kbps``, let REMB move it within ``[min_kbps,
max_kbps]``. With min = max = target the rate is fixed, which also avoids the encoder restart (and key frame)
aiortc does on every >10 % change."""

from __future__ import annotations

import logging
from dataclasses import dataclass

from aiortc.codecs import h264, vpx

LOG = logging.getLogger("vvcast.bitrate")


@dataclass(frozen=True)
class BitrateBounds:
    min_bps: int
    default_bps: int
    max_bps: int


def configure_bitrate(target_kbps: int, min_kbps: int | None = None, max_kbps: int | None = None) -> BitrateBounds:
    """Set VP8's and H.264's start/min/max bitrates (kbit/s); returns the bounds in bit/s."""
    lo = target_kbps if min_kbps is None else min_kbps
    hi = target_kbps if max_kbps is None else max_kbps
    if not 0 < lo <= target_kbps <= hi:
        raise ValueError(f"bitrate: need 0 < min {lo} <= target {target_kbps} <= max {hi} kbit/s")
    bounds = BitrateBounds(lo * 1000, target_kbps * 1000, hi * 1000)
    for module in (vpx, h264):
        module.MIN_BITRATE = bounds.min_bps
        module.DEFAULT_BITRATE = bounds.default_bps
        module.MAX_BITRATE = bounds.max_bps
    LOG.info("video bitrate: start %d kbit/s, REMB range %d-%d kbit/s", target_kbps, lo, hi)
    return bounds


# ---- per-session control (server/stream/quality.py decides, this applies) ------------------------------------

_CONTROLLED: dict[type, type] = {}
_MARK = "_vvcast_bitrate_control"


def _controlled_class(cls: type) -> type | None:
    """``cls`` (an aiortc encoder class with a ``target_bitrate`` property) with the property taken over: the
    receiver's REMB (aiortc's RTCRtpSender sets ``target_bitrate`` from it) is recorded, not applied, once the
    session's controller has set a target (:func:`set_encoder_bitrate`)."""
    if cls in _CONTROLLED.values():
        return cls
    if cls in _CONTROLLED:
        return _CONTROLLED[cls]
    prop = next((k.__dict__["target_bitrate"] for k in cls.__mro__ if "target_bitrate" in k.__dict__), None)
    if not isinstance(prop, property) or prop.fset is None:
        return None
    base_prop: property = prop

    class Controlled(cls):  # type: ignore[valid-type, misc]
        vvcast_remb_bps: int | None = None
        vvcast_target_bps: int | None = None

        @property
        def target_bitrate(self) -> int:
            return base_prop.fget(self)  # type: ignore[misc]

        @target_bitrate.setter
        def target_bitrate(self, bps: int) -> None:
            self.vvcast_remb_bps = int(bps)
            if self.vvcast_target_bps is None:
                base_prop.fset(self, bps)  # type: ignore[misc]

        def vvcast_set_target(self, bps: int) -> None:
            self.vvcast_target_bps = int(bps)
            base_prop.fset(self, int(bps))  # type: ignore[misc]

    Controlled.__name__ = f"Controlled{cls.__name__}"
    _CONTROLLED[cls] = Controlled
    return Controlled


def install_bitrate_control() -> None:
    """Route every encoder aiortc's sender creates through :func:`_controlled_class` (process-wide, idempotent;
    call after the encoder choice: hwaccel, encoder_tuning)."""
    import aiortc.rtcrtpsender

    current = aiortc.rtcrtpsender.get_encoder
    if getattr(current, _MARK, False):
        return

    def get_encoder(codec: object) -> object:
        encoder = current(codec)
        controlled = _controlled_class(type(encoder))
        if controlled is not None:
            encoder.__class__ = controlled
        return encoder

    setattr(get_encoder, _MARK, True)
    aiortc.rtcrtpsender.get_encoder = get_encoder


def sender_encoder(sender: object) -> object | None:
    """The encoder of aiortc's RTCRtpSender (created with its first frame), or None."""
    return getattr(sender, "_RTCRtpSender__encoder", None)


def set_encoder_bitrate(sender: object, kbps: int) -> bool:
    """Make the sender's encoder aim at ``kbps`` (clamped by the process-wide range); False when it has none yet
    or cannot be controlled."""
    encoder = sender_encoder(sender)
    setter = getattr(encoder, "vvcast_set_target", None)
    if setter is None:
        return False
    setter(int(kbps) * 1000)
    return True


def remb_kbps(sender: object) -> float | None:
    """The receiver's latest REMB estimate (kbit/s) as the sender's encoder heard it, or None."""
    bps = getattr(sender_encoder(sender), "vvcast_remb_bps", None)
    return None if bps is None else bps / 1000.0


async def rtcp_report(sender: object) -> tuple[float | None, float | None]:
    """(fraction lost 0..1, round trip ms) from the receiver's latest RTCP receiver report, or Nones."""
    try:
        report = await sender.getStats()  # type: ignore[attr-defined]
    except Exception:
        return None, None
    for s in report.values():
        if getattr(s, "type", "") == "remote-inbound-rtp":
            rtt = getattr(s, "roundTripTime", None)
            return getattr(s, "fractionLost", None), None if rtt is None else rtt * 1000.0
    return None, None
