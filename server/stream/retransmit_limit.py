"""Retransmissions within a budget: each lost packet at most once per :data:`REPEAT_S`, and all of them at most
:data:`SHARE` of the target bitrate.

aiortc's receiver lists every packet it still misses in each NACK it sends (one for each new gap), and aiortc's
sender retransmits every packet listed while it has budget (one retransmission per packet sent, RFC 4588 section
7). Over a bottleneck that is already dropping packets, the same packets are then sent again and again: under
benchmarks/network.py's 3 Mbit/s cap the sender's bytes (media and retransmissions) reached 5-8 Mbit/s for seconds
at a 1-2 Mbit/s target, and kept the queue full. Browsers' senders bound retransmissions the same two ways (not
the same packet again within a round trip; a share of the send rate). :func:`limit_retransmissions` puts it in
place of one aiortc sender's retransmission; what it refuses is counted.
"""

from __future__ import annotations

import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

from server.rtc.sender import history_packet_bytes, history_size, route_retransmissions, sender_encoder

#: a packet is not retransmitted again within this time (s) of its last retransmission (about a round trip)
REPEAT_S = 0.05
#: retransmissions may take this share of the target bitrate (averaged over :data:`WINDOW_S`)
SHARE = 0.15
WINDOW_S = 0.5
_PACKET_BYTES = 1200  # when the packet's size is not known


@dataclass
class RetransmitLimiter:
    """``retransmit(seq)`` when allowed; ``target_bps()`` the stream's target now (None: no rate bound)."""

    retransmit: Callable[[int], Awaitable[None]]
    target_bps: Callable[[], int | None]
    size_of: Callable[[int], int | None] = lambda seq: None
    repeat_s: float = REPEAT_S
    share: float = SHARE
    now_s: Callable[[], float] = time.monotonic
    sent: int = 0
    refused_repeat: int = 0
    refused_rate: int = 0
    _last: dict[int, float] = field(default_factory=dict, init=False)
    _window: list[tuple[float, int]] = field(default_factory=list, init=False)  # (time s, bytes)

    async def __call__(self, seq: int) -> None:
        now = self.now_s()
        last = self._last.get(seq)
        if last is not None and now - last < self.repeat_s:
            self.refused_repeat += 1
            return
        size = self.size_of(seq) or _PACKET_BYTES
        target = self.target_bps()
        if target:
            self._window = [(t, b) for t, b in self._window if now - t < WINDOW_S]
            if (sum(b for _, b in self._window) + size) * 8 > self.share * target * WINDOW_S:
                self.refused_rate += 1
                return
        self._window.append((now, size))
        self._last[seq] = now
        history = history_size()
        if len(self._last) > 4 * history:  # forget the oldest: they have left the history
            for old in sorted(self._last, key=self._last.__getitem__)[: 2 * history]:
                del self._last[old]
        self.sent += 1
        await self.retransmit(seq)


def limit_retransmissions(sender: Any) -> RetransmitLimiter | None:
    """Route aiortc ``sender``'s retransmissions through a :class:`RetransmitLimiter` bounded by its encoder's
    target bitrate, through the RTC seam (server/rtc/sender.py); None where that protection is switched off."""

    def target_bps() -> int | None:
        return getattr(sender_encoder(sender), "target_bitrate", None)

    def make(retransmit: Callable[[int], Awaitable[None]]) -> RetransmitLimiter:
        return RetransmitLimiter(retransmit, target_bps, lambda seq: history_packet_bytes(sender, seq))

    return route_retransmissions(sender, make)
