"""The seam's one process-wide installation, in a fixed order (each step's module says what it changes):

1. check every private name the server's protections need (:func:`server.rtc.names.check`): a missing one raises
   :class:`~server.rtc.names.RtcSeamError`, or with ``allow_degraded`` switches its protection off (logged, listed
   in :class:`SeamReport`);
2. cap DTLS (:mod:`server.rtc.dtls`);
3. loopback ICE host candidates, for the addresses given (:mod:`server.rtc.ice`);
4. the bitrate range (:func:`server.rtc.encoders.set_bitrate_range`);
5. the encoder factory as aiortc's ``get_encoder`` (:func:`server.rtc.encoders.install_encoders`): codec choice,
   tuning, hardware, rate control.

server/stream/process_setup.py calls it, then (``vvcast serve``) the hardware choice, which re-installs the factory's
recipe with NVENC or libx264 for H.264 (server/stream/hwaccel.py's ``configure_encoders``); a later :func:`install`
keeps that choice.

The per-session reach-ins come later, per object: each sender's key-frame and retransmission handlers
(:mod:`server.rtc.sender`, from server/stream/peer.py) and, in the fake headset, each receiver's jitter buffer
(:mod:`server.rtc.receiver`)."""

from __future__ import annotations

from dataclasses import dataclass

from server.rtc import dtls, encoders, ice, names
from server.rtc import receiver as _receiver  # noqa: F401  (registers its names)
from server.rtc import sender as _sender  # noqa: F401  (registers its names)


@dataclass(frozen=True)
class SeamSettings:
    """What :func:`install` sets. dtls_max_version: OpenSSL's version number (0xFEFD: DTLS 1.2).
    loopback_addresses: IPv4 loopback addresses aioice should offer (empty: none). bitrate_bps: (min, start, max)
    bit/s. recipe: the encoders' tuning; keep_hardware: keep the hardware H.264 encoder chosen before
    (server/stream/hwaccel.py chooses it)."""

    dtls_max_version: int
    loopback_addresses: tuple[str, ...]
    bitrate_bps: tuple[int, int, int]
    recipe: encoders.EncoderRecipe
    keep_hardware: bool = True


@dataclass(frozen=True)
class SeamReport:
    """What :func:`install` did: the protections switched off (empty unless degraded running was allowed and a
    name is missing), whether loopback candidates are offered, the H.264 encoder streams start with."""

    switched_off: tuple[str, ...]
    loopback_ice: bool
    h264_encoder: str


def install(settings: SeamSettings, *, allow_degraded: bool = False) -> SeamReport:
    """Install every server-side reach-in into aiortc in the order of the module docstring. ``allow_degraded``: a
    protection whose names are missing is switched off (logged, reported) instead of raising RtcSeamError; one
    switched off stays off. Idempotent; the last call's settings win."""
    names.allow_degraded(allow_degraded)
    names.check(names.SERVER_PROTECTIONS)
    dtls.cap_dtls_version(settings.dtls_max_version)
    for address in settings.loopback_addresses:
        ice.offer_loopback(address)
    encoders.set_bitrate_range(*settings.bitrate_bps)
    encoders.install_encoders(settings.recipe, keep_hardware=settings.keep_hardware)
    return SeamReport(names.switched_off(), ice.loopback_offered(), encoders.h264_encoder_name())
