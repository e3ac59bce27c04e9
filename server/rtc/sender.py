"""aiortc's RTP sender, reached into per session: its encoder, its RTP history, and the two methods its RTCP handler
calls (``_send_keyframe`` for PLI and FIR, ``_retransmit`` for each NACKed packet).

The policies (server/stream/keyframe_throttle.py, retransmit_limit.py) are plain callables; these functions put them
in aiortc's place and return them, or None where the protection is switched off (:mod:`server.rtc.names`)."""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from typing import Any, TypeVar

from server.rtc import names

_MODULE = "aiortc.rtcrtpsender"
names.register(
    names.init_sets(names.BITRATE_CONTROL, _MODULE, "RTCRtpSender", "__encoder"),
    names.function(names.KEYFRAME_THROTTLE, _MODULE, "RTCRtpSender._send_keyframe", ("self",)),
    names.function(names.RETRANSMIT_LIMIT, _MODULE, "RTCRtpSender._retransmit", ("self", "sequence_number")),
    names.init_sets(names.RETRANSMIT_LIMIT, _MODULE, "RTCRtpSender", "__rtp_history"),
    names.attribute(names.RETRANSMIT_LIMIT, "aiortc.rtp", "RTP_HISTORY_SIZE"),
    names.instance_has(names.RETRANSMIT_LIMIT, "aiortc.rtp", "RtpPacket", "payload"),
)
KeyframeHandler = TypeVar("KeyframeHandler", bound=Callable[[], None])
RetransmitHandler = TypeVar("RetransmitHandler", bound=Callable[[int], Awaitable[None]])


def sender_encoder(sender: Any) -> Any | None:
    """The encoder of aiortc's RTCRtpSender (created with its first frame), or None."""
    return getattr(sender, "_RTCRtpSender__encoder", None)


def route_keyframe_requests(
    sender: Any, make: Callable[[Callable[[], None]], KeyframeHandler]
) -> KeyframeHandler | None:
    """Put ``make(aiortc's own _send_keyframe)`` in its place on ``sender``; returns it (None: switched off)."""
    if not names.require(names.KEYFRAME_THROTTLE):
        return None
    handler = make(sender._send_keyframe)
    sender._send_keyframe = handler
    return handler


def route_retransmissions(
    sender: Any, make: Callable[[Callable[[int], Awaitable[None]]], RetransmitHandler]
) -> RetransmitHandler | None:
    """Put ``make(aiortc's own _retransmit)`` in its place on ``sender``; returns it (None: switched off)."""
    if not names.require(names.RETRANSMIT_LIMIT):
        return None
    handler = make(sender._retransmit)
    sender._retransmit = handler
    return handler


def history_packet_bytes(sender: Any, sequence_number: int) -> int | None:
    """The size (bytes, payload and the 12-byte RTP header) of packet ``sequence_number`` in the sender's
    retransmission history, or None when the history no longer holds it."""
    from aiortc.rtp import RTP_HISTORY_SIZE

    history = getattr(sender, "_RTCRtpSender__rtp_history", None) or {}
    packet = history.get(sequence_number % RTP_HISTORY_SIZE)
    return len(packet.payload) + 12 if packet is not None and packet.sequence_number == sequence_number else None


def history_size() -> int:
    """How many packets aiortc's sender keeps for retransmission."""
    from aiortc.rtp import RTP_HISTORY_SIZE

    return RTP_HISTORY_SIZE
