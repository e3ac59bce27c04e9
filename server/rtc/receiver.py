"""aiortc's RTP receiver, reached into by the fake headset's video recovery (headset/video_recovery.py): its
name-mangled video jitter buffer (replaced by :class:`BoundedWaitJitterBuffer`, which uses the buffer's private
``_packets`` / ``_origin`` / ``_capacity`` and overrides ``_is_overdue``), its NACK generator's missing packets, and
its ``_send_rtcp_nack``; and the audio receiver's jitter buffer (replaced by :class:`LossSkippingAudioJitterBuffer`,
which also uses ``remove``)."""

from __future__ import annotations

from typing import Any

from aiortc.jitterbuffer import JitterBuffer, JitterFrame
from aiortc.rtp import RtpPacket
from aiortc.utils import uint16_add, uint16_gt, uint32_add, uint32_gt

from server.rtc import names

_RECEIVER, _BUFFER = "aiortc.rtcrtpreceiver", "aiortc.jitterbuffer"
names.register(
    names.init_sets(names.VIDEO_RECOVERY, _RECEIVER, "RTCRtpReceiver", "__jitter_buffer"),
    names.init_sets(names.VIDEO_RECOVERY, _RECEIVER, "RTCRtpReceiver", "__nack_generator"),
    names.function(names.VIDEO_RECOVERY, _RECEIVER, "RTCRtpReceiver._send_rtcp_nack", ("self", "media_ssrc", "lost")),
    names.instance_has(names.VIDEO_RECOVERY, _RECEIVER, "NackGenerator", "missing"),
    names.function(
        names.VIDEO_RECOVERY, _BUFFER, "JitterBuffer.__init__", ("self", "capacity", "prefetch", "is_video")
    ),
    names.function(names.VIDEO_RECOVERY, _BUFFER, "JitterBuffer.add", ("self", "packet", "retransmitted")),
    names.function(names.VIDEO_RECOVERY, _BUFFER, "JitterBuffer._is_overdue", ("self", "packet")),
    *(names.instance_has(names.VIDEO_RECOVERY, _BUFFER, "JitterBuffer", a, 16) for a in ("_packets", "_origin")),
    names.instance_has(names.VIDEO_RECOVERY, _BUFFER, "JitterBuffer", "_capacity", 16),
    names.function(names.VIDEO_RECOVERY, _BUFFER, "JitterBuffer.remove", ("self", "count")),
)
VIDEO_CLOCK_HZ = 90_000  # RTP's video clock (RFC 7741 section 4.1, RFC 6184 section 5.1)
CAPACITY = 512  # packets, as aiortc's receiver has it for video


class BoundedWaitJitterBuffer(JitterBuffer):
    """aiortc's video :class:`~aiortc.jitterbuffer.JitterBuffer` that waits at most ``max_wait_ms`` for a missing
    packet (aiortc: 1 s), measured like aiortc's on the RTP timestamps of the packets held, and ignores packets of
    frames more than that older than the newest frame seen."""

    def __init__(self, max_wait_ms: float, capacity: int = CAPACITY) -> None:
        super().__init__(capacity=capacity, is_video=True)
        self.max_wait_ticks = int(max_wait_ms * VIDEO_CLOCK_HZ / 1000.0)
        self.gave_up = 0  # frames removed because a packet before them did not come in time
        self.stale_packets = 0  # packets of frames over the wait older than the newest seen, not reassembled
        self._newest: int | None = None  # the newest RTP timestamp seen

    def add(self, packet: RtpPacket, retransmitted: bool = False) -> tuple[bool, list[JitterFrame]]:
        """aiortc's ``add``, except that a packet of a frame more than the wait older than the newest frame seen
        is ignored: after an outage the sender retransmits what the receiver asks for, and the frames those
        packets complete were rendered before it (a headset would show them seconds late)."""
        newest = self._newest
        if newest is not None and uint32_gt(newest, uint32_add(packet.timestamp, self.max_wait_ticks)):
            self.stale_packets += 1
            return False, []
        if newest is None or uint32_gt(packet.timestamp, newest):
            self._newest = packet.timestamp
        return super().add(packet, retransmitted)

    def _is_overdue(self, packet: RtpPacket) -> bool:
        # aiortc's own test with this buffer's wait: the packet just added is more than the wait newer than the
        # oldest packet held (a packet that already left the buffer has no missing packet before it)
        if self._packets[packet.sequence_number % self._capacity] is not packet:
            return False
        count = 0
        while self._packets[(self._origin + count) % self._capacity] is None:  # type: ignore[operator]
            count += 1
        oldest = self._packets[(self._origin + count) % self._capacity]  # type: ignore[operator]
        assert oldest is not None
        overdue = uint32_gt(packet.timestamp, uint32_add(oldest.timestamp, self.max_wait_ticks))
        self.gave_up += int(overdue)
        return overdue

    def waiting_for(self, sequence_number: int) -> bool:
        """Whether ``sequence_number`` is still ahead of the buffer's start (not given up on or released)."""
        origin = self._origin
        return origin is not None and not uint16_gt(origin, sequence_number)

    def media_ssrc(self) -> int | None:
        """The SSRC of the packets held (None while it holds none)."""
        for packet in self._packets:
            if packet is not None:
                return packet.ssrc
        return None


class LossSkippingAudioJitterBuffer(JitterBuffer):
    """aiortc's audio :class:`~aiortc.jitterbuffer.JitterBuffer` (capacity 16, prefetch 4, as its receiver makes
    it) that releases each packet (an Opus packet is one frame) once ``prefetch`` newer sequence numbers have
    arrived, as aiortc's does when nothing is lost, whether or not the packets between came: a missing one is
    skipped then (the decoder goes on; a player conceals the 20 ms); after an outage longer than the buffer (a packet
    over ``capacity`` newer than the newest), what it held is dropped, not played seconds late. aiortc's holds every
    frame behind a lost packet,
    and the newest before it, until the buffer's capacity fills (16 packets, 320 ms) and then releases them at once,
    so a player behind it re-anchors its timeline later after every loss."""

    def __init__(self, capacity: int = 16, prefetch: int = 4) -> None:
        super().__init__(capacity=capacity, prefetch=prefetch)
        self.prefetch = prefetch
        self.skipped = 0  # packets given up on (lost, or later than prefetch newer ones)
        self._newest: int | None = None  # the newest sequence number seen

    def add(self, packet: RtpPacket, retransmitted: bool = False) -> tuple[bool, list[JitterFrame]]:
        if self._origin is not None and self._newest is not None:
            ahead = uint16_add(packet.sequence_number, -self._newest)
            if self._capacity < ahead < 0x8000:  # after an outage: what is held is too old to be played now
                self.skipped += sum(p is not None for p in self._packets)
                self.remove(self._capacity)
                self._origin = None  # aiortc's buffer starts again from this packet
        pli_flag, frames = super().add(packet, retransmitted)
        seq = packet.sequence_number
        if self._newest is None or uint16_gt(seq, self._newest):
            self._newest = seq
        due = uint16_add(self._newest, -self.prefetch)  # the newest sequence number that is due to leave
        while self._origin is not None and not uint16_gt(self._origin, due):
            held = self._packets[self._origin % self._capacity]
            if held is None:
                self.skipped += 1
            else:
                frames.append(JitterFrame(data=held._data, timestamp=held.timestamp))
            self.remove(1)
        return pli_flag, frames


def replace_jitter_buffer(receiver: Any, buffer: JitterBuffer) -> bool:
    """Make ``buffer`` aiortc's ``receiver``'s jitter buffer (before any packet arrives); False when the
    protection is switched off."""
    if not names.require(names.VIDEO_RECOVERY):
        return False
    receiver._RTCRtpReceiver__jitter_buffer = buffer
    return True


def missing_packets(receiver: Any) -> set[int]:
    """The sequence numbers aiortc's receiver's NACK generator still misses (empty: none, or no generator)."""
    generator = getattr(receiver, "_RTCRtpReceiver__nack_generator", None)
    return set() if generator is None else set(generator.missing)


async def send_nack(receiver: Any, media_ssrc: int, lost: list[int]) -> None:
    """Send one RTCP NACK for ``lost`` (sequence numbers) of stream ``media_ssrc`` through aiortc's receiver."""
    await receiver._send_rtcp_nack(media_ssrc, lost)
