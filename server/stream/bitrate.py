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
