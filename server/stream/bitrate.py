"""The video encoders' target bitrate: the process-wide range and each session's target.

aiortc's VP8 and H.264 encoders start at their module's ``DEFAULT_BITRATE`` and clamp every later target (the
receiver's REMB estimate) into ``[MIN_BITRATE, MAX_BITRATE]`` (aiortc/codecs/vpx.py, h264.py: VP8 0.25-1.5 Mbit/s
starting at 0.5, H.264 0.5-3 Mbit/s starting at 1), which looks blocky at 640x480. :func:`bitrate_bounds` gives the
range the server sets once at start-up through the RTC seam (server/rtc/encoders.py): start at ``target_kbps``, let
REMB move it within ``[min_kbps, max_kbps]``. With min = max = target the rate is fixed, which also avoids the
encoder restart (and key frame) aiortc does on every >10 % change.

Per session, server/stream/quality.py decides and :func:`set_encoder_bitrate` applies: the seam's encoders record
the receiver's REMB instead of applying it once the session's controller has set a target."""

from __future__ import annotations

import logging
from dataclasses import dataclass

from server.rtc import encoders as rtc_encoders
from server.rtc.sender import sender_encoder

LOG = logging.getLogger("vvcast.bitrate")


@dataclass(frozen=True)
class BitrateBounds:
    """A bitrate range in bit/s: REMB moves the target within [min_bps, max_bps], starting at default_bps."""

    min_bps: int
    default_bps: int
    max_bps: int


def bitrate_bounds(target_kbps: int, min_kbps: int | None = None, max_kbps: int | None = None) -> BitrateBounds:
    """The start/min/max bitrates (bit/s) for a target and range in kbit/s (min and max default to the target);
    ValueError when they are not ordered."""
    lo = target_kbps if min_kbps is None else min_kbps
    hi = target_kbps if max_kbps is None else max_kbps
    if not 0 < lo <= target_kbps <= hi:
        raise ValueError(f"bitrate: need 0 < min {lo} <= target {target_kbps} <= max {hi} kbit/s")
    return BitrateBounds(lo * 1000, target_kbps * 1000, hi * 1000)


def configure_bitrate(target_kbps: int, min_kbps: int | None = None, max_kbps: int | None = None) -> BitrateBounds:
    """Set VP8's and H.264's start/min/max bitrates (kbit/s) through the seam; returns the bounds in bit/s."""
    bounds = bitrate_bounds(target_kbps, min_kbps, max_kbps)
    rtc_encoders.set_bitrate_range(bounds.min_bps, bounds.default_bps, bounds.max_bps)
    LOG.info(
        "video bitrate: start %d kbit/s, REMB range %d-%d kbit/s",
        target_kbps,
        bounds.min_bps // 1000,
        bounds.max_bps // 1000,
    )
    return bounds


def set_encoder_bitrate(sender: object, kbps: int) -> bool:
    """Make the sender's encoder aim at ``kbps`` (clamped by the process-wide range); False when it has none yet
    or cannot be controlled."""
    return rtc_encoders.set_target(sender_encoder(sender), int(kbps) * 1000)


def remb_kbps(sender: object) -> float | None:
    """The receiver's latest REMB estimate (kbit/s) as the sender's encoder heard it, or None."""
    bps = rtc_encoders.remb_bps(sender_encoder(sender))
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
