"""Keep aiortc's DTLS handshake within what it can carry: DTLS 1.2.

With cryptography 51 (OpenSSL 4.1) the DTLS 1.3 ClientHello carries a post-quantum key share and grows to
about 1650 bytes; aiortc cuts datagrams at 1500 bytes, so the handshake times out (ICE connected, peer
connection stuck in ``connecting``, ``DTLS handshake failed``). pyproject pins cryptography 50.0.2, and
:func:`cap_dtls_at_1_2` caps aiortc's DTLS context at 1.2 as well (through the RTC seam, server/rtc/dtls.py), so a
newer cryptography does not break it again. Process-wide start-up configuration, idempotent; the fake headset calls
it too. tests/server/stream/test_dtls.py connects two real peers and fails loudly if DTLS breaks."""

from __future__ import annotations

from server.rtc import dtls as rtc_dtls

DTLS1_2_VERSION = 0xFEFD


def dtls_capped() -> bool:
    """Whether aiortc's DTLS contexts are capped at 1.2 now."""
    return rtc_dtls.dtls_max_version() == DTLS1_2_VERSION


def cap_dtls_at_1_2() -> bool:
    """Make every DTLS context aiortc creates refuse versions above DTLS 1.2; False when the protection is switched
    off (server/rtc/names.py)."""
    return rtc_dtls.cap_dtls_version(DTLS1_2_VERSION)
