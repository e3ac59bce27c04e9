"""How the fake headset's video receiver recovers from lost packets: sooner than aiortc's own, as a headset must.

aiortc's receiver (1.17) asks for a lost packet once, when it sees the gap (a NACK, RFC 4585), and waits up to one
second (``aiortc.jitterbuffer.MAX_VIDEO_WAIT``) for it before giving up and asking for a key frame (PLI). Every
frame behind the missing packet waits with it. Under 2 % random loss each way, a retransmission or its NACK is lost
too about once in 25 losses, and the video froze for 1.1 s each time (benchmarks/network.py, docs/measurements.md):
for a headset that drops any frame shown more than ``LATE_DROP_MS`` (150 ms) after its target anyway, a frame held
longer is lost whatever arrives. So, like a browser's receiver (which repeats NACKs about once a round trip):

- :class:`HeadsetJitterBuffer` gives up on a missing packet after ``max_wait_ms`` (default
  :data:`MAX_WAIT_MS`) and asks for a key frame at once, and ignores packets of frames more than that older than
  the newest frame seen (after a 3 s blackout, retransmissions completed five frames rendered before it, shown
  3 s late); aiortc's buffer otherwise, unchanged;
- :class:`NackRepeater` asks again, every ``interval_ms`` (default :data:`RENACK_MS`), for packets still missing
  that the buffer still waits for, each at most :data:`MAX_NACKS` times.

Both reach into aiortc's receiver (its name-mangled jitter buffer and NACK generator) and are installed per
receiver by :func:`install`, which returns None (aiortc's behaviour kept, with a warning) when that receiver does
not have them: tests/headset/test_video_recovery.py checks them against aiortc's own buffer and a live lossy link.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from dataclasses import dataclass, field
from typing import Any

from aiortc.jitterbuffer import JitterBuffer, JitterFrame
from aiortc.rtp import RtpPacket
from aiortc.utils import uint16_gt, uint32_add, uint32_gt

log = logging.getLogger(__name__)

#: how long (ms) a missing video packet is waited for: the headset's late-drop limit (frames behind it are late)
MAX_WAIT_MS = 150.0
#: how often (ms) packets still missing are asked for again
RENACK_MS = 40.0
#: how many times in all one packet is asked for
MAX_NACKS = 4
VIDEO_CLOCK_HZ = 90_000  # RTP's video clock (RFC 7741 section 4.1, RFC 6184 section 5.1)
_CAPACITY = 512  # packets, as aiortc's receiver has it for video
#: the names of :meth:`VideoRecovery.counts`, in order
COUNT_NAMES = ("gave_up", "stale_packets", "nacks_repeated")


class HeadsetJitterBuffer(JitterBuffer):
    """aiortc's video :class:`~aiortc.jitterbuffer.JitterBuffer` that waits at most ``max_wait_ms`` for a missing
    packet (aiortc: 1 s), measured like aiortc's on the RTP timestamps of the packets held."""

    def __init__(self, max_wait_ms: float = MAX_WAIT_MS, capacity: int = _CAPACITY) -> None:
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


@dataclass
class NackRepeater:
    """Asks the sender again for packets the receiver's NACK generator still misses and the buffer still waits for:
    every ``interval_ms``, each packet at most ``max_nacks`` times in all (aiortc's first NACK included)."""

    receiver: Any
    buffer: HeadsetJitterBuffer
    interval_ms: float = RENACK_MS
    max_nacks: int = MAX_NACKS
    sent: int = 0  # NACK packets sent here
    _asked: dict[int, int] = field(default_factory=dict)
    _task: asyncio.Task[None] | None = None

    def start(self) -> None:
        self._task = asyncio.ensure_future(self._run())

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task

    def due(self) -> list[int]:
        """The sequence numbers to ask for now (and counts them as asked)."""
        missing = _nack_generator(self.receiver).missing
        for seq in [s for s in self._asked if s not in missing]:
            del self._asked[seq]
        out = []
        for seq in sorted(missing):
            asked = self._asked.get(seq, 1)  # aiortc asked once when it saw the gap
            if asked < self.max_nacks and self.buffer.waiting_for(seq):
                self._asked[seq] = asked + 1
                out.append(seq)
        return out

    async def _run(self) -> None:
        while True:
            await asyncio.sleep(self.interval_ms / 1000.0)
            lost = self.due()
            ssrc = self._media_ssrc()
            if lost and ssrc is not None:
                try:
                    await self.receiver._send_rtcp_nack(ssrc, lost)
                except ConnectionError:  # the transport is closing
                    return
                self.sent += 1

    def _media_ssrc(self) -> int | None:
        for packet in self.buffer._packets:
            if packet is not None:
                return packet.ssrc
        return None


def _nack_generator(receiver: Any) -> Any:
    return getattr(receiver, "_RTCRtpReceiver__nack_generator", None)


@dataclass
class VideoRecovery:
    """What :func:`install` put on a receiver; :meth:`stop` when its link closes."""

    buffer: HeadsetJitterBuffer
    repeater: NackRepeater | None

    async def stop(self) -> None:
        if self.repeater is not None:
            await self.repeater.stop()

    def counts(self) -> dict[str, int]:
        """Frames given up on (a packet before them overdue), stale packets ignored, NACKs repeated."""
        sent = 0 if self.repeater is None else self.repeater.sent
        return dict(zip(COUNT_NAMES, (self.buffer.gave_up, self.buffer.stale_packets, sent), strict=True))


def install(
    receiver: Any, max_wait_ms: float = MAX_WAIT_MS, renack_ms: float | None = RENACK_MS
) -> VideoRecovery | None:
    """Give aiortc's video ``receiver`` a :class:`HeadsetJitterBuffer` and (``renack_ms`` not None) start a
    :class:`NackRepeater` on it. Before any packet arrives, in the event loop. None, with a warning, where this
    aiortc's receiver has not the attributes this reaches for (aiortc's own recovery is then kept)."""
    if not hasattr(receiver, "_RTCRtpReceiver__jitter_buffer") or _nack_generator(receiver) is None:
        log.warning("aiortc's receiver has no video jitter buffer or NACK generator here: its own recovery is kept")
        return None
    buffer = HeadsetJitterBuffer(max_wait_ms)
    receiver._RTCRtpReceiver__jitter_buffer = buffer
    repeater = None
    if renack_ms is not None:
        repeater = NackRepeater(receiver, buffer, renack_ms)
        repeater.start()
    return VideoRecovery(buffer, repeater)
