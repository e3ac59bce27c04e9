"""Per-session message rate limit: a token bucket (``rate_per_s`` tokens a second, a burst of one second's
worth) plus a hard limit on refused messages per second past which the session is ended as a flood."""

from __future__ import annotations

import time
from collections.abc import Callable
from enum import Enum


class Verdict(Enum):
    ACCEPT = "accept"
    REFUSE = "refuse"  # over the rate: answer (once a second) with rate_limited
    REFUSE_SILENTLY = "refuse_silently"  # over the rate, already answered this second
    FLOOD = "flood"  # past the hard limit: end the session


class RateLimiter:
    def __init__(
        self, rate_per_s: float, flood_refusals_per_s: int, clock: Callable[[], float] = time.monotonic
    ) -> None:
        if rate_per_s <= 0 or flood_refusals_per_s < 1:
            raise ValueError("rate_per_s must be > 0 and flood_refusals_per_s >= 1")
        self.rate_per_s = float(rate_per_s)
        self.capacity = float(rate_per_s)
        self.flood_refusals_per_s = flood_refusals_per_s
        self._clock = clock
        self._tokens = self.capacity
        self._last = clock()
        self._window_start = self._last
        self._refused_in_window = 0
        self.refused_total = 0

    def check(self) -> Verdict:
        now = self._clock()
        self._tokens = min(self.capacity, self._tokens + (now - self._last) * self.rate_per_s)
        self._last = now
        if now - self._window_start >= 1.0:
            self._window_start = now
            self._refused_in_window = 0
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return Verdict.ACCEPT
        self._refused_in_window += 1
        self.refused_total += 1
        if self._refused_in_window > self.flood_refusals_per_s:
            return Verdict.FLOOD
        return Verdict.REFUSE if self._refused_in_window == 1 else Verdict.REFUSE_SILENTLY
