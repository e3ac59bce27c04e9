"""Per-session rate limits: token buckets for messages (``rate_per_s`` a second, a burst of one second's worth) and
for bytes (``bytes_per_s``, a burst of one second's worth or one largest message, whichever is more), plus a hard
limit on refused messages per second past which the session is ended as a flood."""

from __future__ import annotations

import time
from collections.abc import Callable
from enum import Enum


class Verdict(Enum):
    ACCEPT = "accept"
    REFUSE = "refuse"  # over the rate: answer (once a second) with rate_limited
    REFUSE_SILENTLY = "refuse_silently"  # over the rate, already answered this second
    FLOOD = "flood"  # past the hard limit: end the session


class _Bucket:
    def __init__(self, rate_per_s: float, capacity: float, now: float) -> None:
        self.rate_per_s = rate_per_s
        self.capacity = capacity
        self.tokens = capacity
        self._last = now

    def refill(self, now: float) -> None:
        self.tokens = min(self.capacity, self.tokens + (now - self._last) * self.rate_per_s)
        self._last = now


class RateLimiter:
    def __init__(
        self,
        rate_per_s: float,
        flood_refusals_per_s: int,
        clock: Callable[[], float] = time.monotonic,
        *,
        bytes_per_s: float | None = None,
        max_message_bytes: int = 0,
    ) -> None:
        if rate_per_s <= 0 or flood_refusals_per_s < 1 or (bytes_per_s is not None and bytes_per_s <= 0):
            raise ValueError("rate_per_s and bytes_per_s must be > 0 and flood_refusals_per_s >= 1")
        self.rate_per_s = float(rate_per_s)
        self.capacity = float(rate_per_s)
        self.flood_refusals_per_s = flood_refusals_per_s
        self._clock = clock
        now = clock()
        self._messages = _Bucket(self.rate_per_s, self.capacity, now)
        self._bytes = None if bytes_per_s is None else _Bucket(bytes_per_s, max(bytes_per_s, max_message_bytes), now)
        self._window_start = now
        self._refused_in_window = 0
        self.refused_total = 0
        self.last_refusal = ""  # "messages" or "bytes": which limit refused the last message

    def check(self, n_bytes: int = 0) -> Verdict:
        """Take one message of ``n_bytes`` bytes out of the budgets."""
        now = self._clock()
        self._messages.refill(now)
        if self._bytes is not None:
            self._bytes.refill(now)
        if now - self._window_start >= 1.0:
            self._window_start = now
            self._refused_in_window = 0
        bytes_ok = self._bytes is None or self._bytes.tokens >= n_bytes
        if self._messages.tokens >= 1.0 and bytes_ok:
            self._messages.tokens -= 1.0
            if self._bytes is not None:
                self._bytes.tokens -= n_bytes
            return Verdict.ACCEPT
        self.last_refusal = "bytes" if not bytes_ok else "messages"
        self._refused_in_window += 1
        self.refused_total += 1
        if self._refused_in_window > self.flood_refusals_per_s:
            return Verdict.FLOOD
        return Verdict.REFUSE if self._refused_in_window == 1 else Verdict.REFUSE_SILENTLY
