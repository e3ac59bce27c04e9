"""Process-wide media set-up for serving: malloc settings, then the RTC seam (server/rtc/install.py) with this
server's policy: DTLS capped at 1.2, loopback ICE candidates when bound to loopback, the configured bitrate range,
and the encoder factory's recipe (server/stream/encoder_tuning.py) with the GPU/encoder choice
(server/stream/hwaccel.py)."""

from __future__ import annotations

import logging
from typing import Any

from server.config import ServerConfig

LOG = logging.getLogger("vvcast.app")


def detect_hardware() -> Any:
    """server.stream.hwaccel's HardwareInfo with its encoders configured, or None without that module."""
    try:
        from server.stream import hwaccel
    except ImportError as exc:
        LOG.warning("hardware detection unavailable (server.stream.hwaccel: %s); using aiortc's own encoders", exc)
        return None
    info = hwaccel.detect_hardware()
    hwaccel.configure_encoders(info)
    LOG.info("hardware: %s", info.summary() if hasattr(info, "summary") else info)
    for reason in getattr(info, "reasons", ()):
        LOG.info("hardware: %s", reason)
    return info


def configure_process(config: ServerConfig, *, hardware: bool = True, allow_degraded: bool | None = None) -> Any:
    """Process-wide start-up set-up for serving ``config``: at most two malloc arenas and a fixed mmap threshold
    (server/stream/malloc_tuning.py), then the RTC seam's :func:`~server.rtc.install.install` (its start-up check of
    aiortc's private names first: RtcSeamError when one is missing, unless degraded running is allowed by
    ``allow_degraded``, default the config's ``allow_degraded_rtc``), and (``hardware``) the GPU/encoder choice,
    which without ``hardware`` stays as chosen before (libx264 when nothing was). Returns the HardwareInfo (or
    None). Idempotent; call before the first session."""
    from server.rtc.install import SeamSettings, install
    from server.stream.bitrate import bitrate_bounds
    from server.stream.dtls import DTLS1_2_VERSION
    from server.stream.encoder_tuning import recipe
    from server.stream.ice import loopback_address
    from server.stream.malloc_tuning import tune_malloc

    tune_malloc()
    if allow_degraded is None:
        allow_degraded = config.allow_degraded_rtc
    lo, hi = config.bitrate_bounds_kbps
    bounds = bitrate_bounds(config.bitrate_kbps, lo, hi)
    address = loopback_address(config.host, config.loopback_ice)
    settings = SeamSettings(
        dtls_max_version=DTLS1_2_VERSION,
        loopback_addresses=() if address is None else (address,),
        bitrate_bps=(bounds.min_bps, bounds.default_bps, bounds.max_bps),
        recipe=recipe(),
        keep_hardware=True,
    )
    report = install(settings, allow_degraded=allow_degraded)
    if report.loopback_ice and address is not None:
        LOG.info("ICE: loopback candidates on (bound to %s)", config.host)
    LOG.info(
        "video bitrate: start %d kbit/s, REMB range %d-%d kbit/s",
        config.bitrate_kbps,
        bounds.min_bps // 1000,
        bounds.max_bps // 1000,
    )
    if not hardware:
        return None
    info = detect_hardware()
    from server.rtc.nvenc_sessions import set_limit

    set_limit(config.nvenc_sessions, getattr(info, "gpu", None))
    return info
