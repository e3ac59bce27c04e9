"""aiortc's DTLS context, capped at a protocol version: the wrap of ``RTCCertificate._create_ssl_context``."""

from __future__ import annotations

import functools
import logging
from typing import Any

from server.rtc import names

LOG = logging.getLogger("vvcast.rtc")
_MODULE = "aiortc.rtcdtlstransport"
names.register(names.function(names.DTLS_CAP, _MODULE, "RTCCertificate._create_ssl_context", ("self", "srtp_profiles")))
_MARK = "_vvcast_max_version"


def dtls_max_version() -> int | None:
    """The highest DTLS version aiortc's contexts accept now (OpenSSL's number), or None when not capped."""
    from aiortc.rtcdtlstransport import RTCCertificate

    return getattr(RTCCertificate._create_ssl_context, _MARK, None)


def cap_dtls_version(max_version: int) -> bool:
    """Make every DTLS context aiortc creates refuse versions above ``max_version`` (OpenSSL's number, e.g.
    0xFEFD for DTLS 1.2). Process-wide, idempotent; False when the protection is switched off
    (:func:`names.require`)."""
    if not names.require(names.DTLS_CAP):
        return False
    from aiortc.rtcdtlstransport import RTCCertificate

    current = RTCCertificate._create_ssl_context
    if getattr(current, _MARK, None) == max_version:
        return True
    original = getattr(current, "__wrapped__", current) if getattr(current, _MARK, None) is not None else current

    @functools.wraps(original)
    def _create_ssl_context(self: RTCCertificate, *args: Any, **kwargs: Any) -> Any:
        ctx = original(self, *args, **kwargs)
        ctx.set_max_proto_version(max_version)
        return ctx

    setattr(_create_ssl_context, _MARK, max_version)
    RTCCertificate._create_ssl_context = _create_ssl_context  # type: ignore[method-assign]
    LOG.debug("DTLS capped at version %#x", max_version)
    return True
