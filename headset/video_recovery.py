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

Both reach into aiortc's receiver (its name-mangled jitter buffer and NACK generator) through the RTC seam
(server/rtc/receiver.py, which checks those names) and are installed per receiver by :func:`install`:
tests/headset/test_video_recovery.py checks them against aiortc's own buffer and a live lossy link.
"""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import dataclass, field
from typing import Any

from server.rtc.names import VIDEO_RECOVERY, require
from server.rtc.receiver import (
    CAPACITY,
    BoundedWaitJitterBuffer,
    missing_packets,
    replace_jitter_buffer,
    send_nack,
)

#: how long (ms) a missing video packet is waited for: the headset's late-drop limit (frames behind it are late)
MAX_WAIT_MS = 150.0
#: how often (ms) packets still missing are asked for again
RENACK_MS = 40.0
#: how many times in all one packet is asked for
MAX_NACKS = 4
#: the names of :meth:`VideoRecovery.counts`, in order
COUNT_NAMES = ("gave_up", "stale_packets", "nacks_repeated")


class HeadsetJitterBuffer(BoundedWaitJitterBuffer):
    """aiortc's video jitter buffer that waits at most ``max_wait_ms`` for a missing packet (aiortc: 1 s) and
    ignores packets of frames more than that older than the newest seen (server/rtc/receiver.py)."""

    def __init__(self, max_wait_ms: float = MAX_WAIT_MS, capacity: int = CAPACITY) -> None:
        super().__init__(max_wait_ms, capacity)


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
        missing = missing_packets(self.receiver)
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
            ssrc = self.buffer.media_ssrc()
            if lost and ssrc is not None:
                try:
                    await send_nack(self.receiver, ssrc, lost)
                except ConnectionError:  # the transport is closing
                    return
                self.sent += 1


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
    :class:`NackRepeater` on it. Before any packet arrives, in the event loop. The RTC seam checks the names this
    needs first (server/rtc/names.py): RtcSeamError naming them when this aiortc lacks one, or None (aiortc's own
    recovery kept, logged) when degraded running was allowed."""
    if not require(VIDEO_RECOVERY):
        return None
    buffer = HeadsetJitterBuffer(max_wait_ms)
    replace_jitter_buffer(receiver, buffer)
    repeater = None
    if renack_ms is not None:
        repeater = NackRepeater(receiver, buffer, renack_ms)
        repeater.start()
    return VideoRecovery(buffer, repeater)
