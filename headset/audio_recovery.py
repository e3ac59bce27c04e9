"""How the fake headset's audio receiver gets over a lost packet: it waits for it as long as for any frame, then
goes on without it, as a player's jitter buffer does (WebRTC's NetEq conceals the 20 ms), instead of aiortc's
holding every frame behind it until its buffer fills (320 ms) and releasing them at once: under 2 % loss the sound
then played 200 ms late after each loss while the playout timeline caught up
(server/rtc/receiver.py ``LossSkippingAudioJitterBuffer``; tests/headset/test_audio_recovery.py)."""

from __future__ import annotations

from typing import Any

from server.rtc.names import VIDEO_RECOVERY, require
from server.rtc.receiver import LossSkippingAudioJitterBuffer, replace_jitter_buffer


def install(receiver: Any) -> LossSkippingAudioJitterBuffer | None:
    """Give aiortc's audio ``receiver`` a :class:`LossSkippingAudioJitterBuffer` (before any packet arrives). The
    RTC seam checks the names it needs first: RtcSeamError naming them when this aiortc lacks one, or None
    (aiortc's own buffer kept) when degraded running was allowed."""
    if not require(VIDEO_RECOVERY):
        return None
    buffer = LossSkippingAudioJitterBuffer()
    replace_jitter_buffer(receiver, buffer)
    return buffer
