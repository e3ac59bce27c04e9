"""Key frames on request, at most one per :data:`MIN_INTERVAL_S`.

aiortc's RTCRtpSender forces a key frame for every PLI or FIR it receives (RFC 4585 section 6.3.1). A receiver
asks again for each frame it cannot decode while it waits, and each of those requests arriving after the key frame
left but before it arrived starts another one; over a bottleneck each key frame then costs losses that ask for the
next (benchmarks/network.py's 3 Mbit/s cap: intervals of back-to-back key frames at several times the target
bitrate). Browsers' senders hold requests back the same way. :func:`throttle_keyframes` puts it on one sender: a request
within the interval of the last key frame is not dropped but deferred to the interval's end (one key frame then,
however many requests came), so a receiver whose key frame was lost still gets the next one.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from server.rtc.sender import route_keyframe_requests

#: the shortest time (s) between two key frames sent on request
MIN_INTERVAL_S = 0.5


@dataclass
class KeyframeThrottle:
    """Calls ``send_keyframe`` at once, or at ``min_interval_s`` after the last call, at most once per interval.
    ``now_s``: a monotonic clock (s)."""

    send_keyframe: Callable[[], None]
    min_interval_s: float = MIN_INTERVAL_S
    now_s: Callable[[], float] = time.monotonic
    requests: int = 0  # requests heard
    sent: int = 0  # key frames asked of the encoder
    _last_s: float | None = field(default=None, init=False)
    _deferred: asyncio.TimerHandle | None = field(default=None, init=False)

    def request(self) -> None:
        self.requests += 1
        if self._deferred is not None:
            return  # one is already on its way
        now = self.now_s()
        wait = 0.0 if self._last_s is None else self._last_s + self.min_interval_s - now
        if wait <= 0.0:
            self._send()
        else:
            self._deferred = asyncio.get_running_loop().call_later(wait, self._send)

    def _send(self) -> None:
        self._deferred = None
        self._last_s = self.now_s()
        self.sent += 1
        self.send_keyframe()

    def cancel(self) -> None:
        if self._deferred is not None:
            self._deferred.cancel()
            self._deferred = None


def throttle_keyframes(sender: Any, min_interval_s: float = MIN_INTERVAL_S) -> KeyframeThrottle | None:
    """Route aiortc ``sender``'s key frame requests (PLI and FIR) through a :class:`KeyframeThrottle`, through the
    RTC seam (server/rtc/sender.py); None where that protection is switched off."""
    made: list[KeyframeThrottle] = []

    def make(send_keyframe: Callable[[], None]) -> Callable[[], None]:
        made.append(KeyframeThrottle(send_keyframe, min_interval_s))
        return made[0].request

    return made[0] if route_keyframe_requests(sender, make) is not None else None
