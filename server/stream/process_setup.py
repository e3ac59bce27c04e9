"""Process-wide media set-up for serving: DTLS capped at 1.2, loopback ICE candidates, encoder bitrates, VP8
without the denoiser, and the GPU/encoder choice (server/stream/hwaccel.py)."""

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


def configure_process(config: ServerConfig, *, hardware: bool = True) -> Any:
    """Process-wide start-up set-up for serving ``config``: DTLS capped at 1.2, loopback ICE candidates when
    bound to loopback (or forced by ``loopback_ice``), encoder bitrates, VP8 without the denoiser, at most two
    malloc arenas and a fixed mmap threshold (server/stream/malloc_tuning.py), and (``hardware``) the GPU/encoder
    choice. Returns the HardwareInfo (or None). Idempotent; call before the first session."""
    from server.stream.bitrate import configure_bitrate, install_bitrate_control
    from server.stream.dtls import cap_dtls_at_1_2
    from server.stream.encoder_tuning import install_vp8_encoder
    from server.stream.ice import prepare_loopback_ice
    from server.stream.malloc_tuning import tune_malloc

    tune_malloc()
    cap_dtls_at_1_2()
    if prepare_loopback_ice(config.host, config.loopback_ice):
        LOG.info("ICE: loopback candidates on (bound to %s)", config.host)
    lo, hi = config.bitrate_bounds_kbps
    configure_bitrate(config.bitrate_kbps, lo, hi)
    info = detect_hardware() if hardware else None
    install_vp8_encoder()  # after hwaccel, which may re-point aiortc's get_encoder
    install_bitrate_control()  # after both: each session's quality controller sets its encoder's target
    return info
