"""Keep aiortc's DTLS handshake within what it can carry: DTLS 1.2.

With cryptography 51 (OpenSSL 4.1) the DTLS 1.3 ClientHello carries a post-quantum key share and grows to
about 1650 bytes; aiortc cuts datagrams at 1500 bytes, so the handshake times out (ICE connected, peer
connection stuck in ``connecting``, ``DTLS handshake failed``). pyproject pins cryptography 50.0.2, and
:func:`cap_dtls_at_1_2` caps aiortc's DTLS context at 1.2 as well, so a newer cryptography does not break it
again. Process-wide start-up configuration, idempotent. tests/server/stream/test_dtls.py connects two real peers and
fails loudly if DTLS breaks."""

from __future__ import annotations

import functools
import logging
from typing import Any

from aiortc.rtcdtlstransport import RTCCertificate

LOG = logging.getLogger("vvcast.dtls")
DTLS1_2_VERSION = 0xFEFD
_MARK = "_vvcast_dtls12"


def dtls_capped() -> bool:
    return bool(getattr(RTCCertificate._create_ssl_context, _MARK, False))


def cap_dtls_at_1_2() -> None:
    """Make every DTLS context aiortc creates refuse versions above DTLS 1.2."""
    if dtls_capped():
        return
    original = RTCCertificate._create_ssl_context

    @functools.wraps(original)
    def _create_ssl_context(self: RTCCertificate, *args: Any, **kwargs: Any) -> Any:
        ctx = original(self, *args, **kwargs)
        ctx.set_max_proto_version(DTLS1_2_VERSION)
        return ctx

    setattr(_create_ssl_context, _MARK, True)
    RTCCertificate._create_ssl_context = _create_ssl_context  # type: ignore[method-assign]
    LOG.debug("DTLS capped at 1.2")
