"""The closed-loop look-ahead: a robust sliding estimate of the measured motion-to-photon latency (M2P).

M2P(frame) = client time the frame was shown - client time of the pose it was rendered from (both ms on the
client's clock, so no clock sync is involved). Each frame is predicted to pose time + the estimate, a quantile
(default the median) of the last ``window`` M2P samples, clamped to ``[min_ms, max_ms]``. ``fixed_ms``
overrides the estimate (``--lat-ms`` / ``set_lookahead``)."""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass

#: M2P samples outside this range (ms) are refused as implausible (client clock jumps, wrong frame numbers)
PLAUSIBLE_M2P_MS = (0.0, 5000.0)


def sorted_quantile(values: list[float], q: float) -> float:
    """The ``q`` quantile of an ascending list with linear interpolation (numpy.percentile's default)."""
    if not values:
        raise ValueError("quantile of no values")
    pos = q * (len(values) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(values) - 1)
    return values[lo] + (values[hi] - values[lo]) * (pos - lo)


@dataclass(frozen=True)
class M2PSummary:
    p50_ms: float | None
    p95_ms: float | None
    n: int

    def to_json(self) -> dict[str, float | int | None]:
        def r(v: float | None) -> float | None:
            return None if v is None else round(v, 2)

        return {"p50": r(self.p50_ms), "p95": r(self.p95_ms), "n": self.n}


class SlidingQuantile:
    """The last ``window`` samples kept both in arrival order and sorted; O(window) per update."""

    def __init__(self, window: int) -> None:
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self.window = window
        self._fifo: deque[float] = deque()
        self._sorted: list[float] = []

    def add(self, value: float) -> None:
        self._fifo.append(value)
        bisect.insort(self._sorted, value)
        if len(self._fifo) > self.window:
            old = self._fifo.popleft()
            del self._sorted[bisect.bisect_left(self._sorted, old)]

    def quantile(self, q: float) -> float | None:
        return sorted_quantile(self._sorted, q) if self._sorted else None

    def __len__(self) -> int:
        return len(self._fifo)

    def clear(self) -> None:
        self._fifo.clear()
        self._sorted.clear()


class LookaheadEstimator:
    """Per-session look-ahead (ms). ``value_ms`` is what the next frame is predicted forward by."""

    def __init__(
        self,
        min_ms: float = 0.0,
        max_ms: float = 250.0,
        init_ms: float = 50.0,
        window: int = 60,
        quantile: float = 0.5,
        fixed_ms: float | None = None,
    ) -> None:
        if not 0 <= min_ms <= max_ms:
            raise ValueError(f"need 0 <= min_ms ({min_ms}) <= max_ms ({max_ms})")
        if not 0 <= quantile <= 1:
            raise ValueError(f"quantile {quantile} is not in [0, 1]")
        self.min_ms = min_ms
        self.max_ms = max_ms
        self.init_ms = init_ms
        self.quantile = quantile
        self.fixed_ms = fixed_ms
        self._samples = SlidingQuantile(window)
        self.refused = 0

    def add(self, m2p_ms: float) -> bool:
        """Take one measured M2P; False (and counted in ``refused``) when it is implausible."""
        lo, hi = PLAUSIBLE_M2P_MS
        if not (math.isfinite(m2p_ms) and lo <= m2p_ms <= hi):
            self.refused += 1
            return False
        self._samples.add(m2p_ms)
        return True

    def fix(self, lat_ms: float | None) -> None:
        """Fix the look-ahead at ``lat_ms``; None returns to the measured estimate."""
        self.fixed_ms = lat_ms

    @property
    def measured_ms(self) -> float | None:
        """The sliding quantile of the measured M2P, unclamped; None before any sample."""
        return self._samples.quantile(self.quantile)

    @property
    def value_ms(self) -> float:
        if self.fixed_ms is not None:
            return self.fixed_ms
        measured = self.measured_ms
        base = self.init_ms if measured is None else measured
        return min(self.max_ms, max(self.min_ms, base))

    def summary(self) -> M2PSummary:
        return M2PSummary(self._samples.quantile(0.5), self._samples.quantile(0.95), len(self._samples))
