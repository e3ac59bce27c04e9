"""The closed-loop look-ahead: robust sliding estimates of when a frame will be shown.

M2P(frame) = client time the frame was shown - client time of the pose it was rendered from (both ms on the
client's clock, so no clock sync is involved). It is measured and reported as such, but it is not the best aim:
the newest pose is 0-17 ms old when a render starts (60 Hz poses, 30 fps ticks), so ``pose time + median(M2P)``
misses the shown time by that jitter. Each frame is instead aimed at

    target = tick (client clock) + estimate of (shown - tick)

where tick is the server time (ms) the frame's render started, moved to the client's clock with the ping/pong
clock offset (client - server, :mod:`server.session.clock`), and the estimate is a quantile (default the median) of the
last ``window`` (shown - tick) samples. The look-ahead ``target - pose time`` is clamped to ``[min_ms, max_ms]``.

(shown - tick) is the server's own part, (sent - tick): the render and the wait for the encoder to take the frame,
known the moment the encoder takes it, and the rest, (shown - sent): encode, network, decode, the display's wait,
known only from the client's report a round trip later. When the content's cost changes (a figure coming into
view: renders of 4 ms became 14, the server's part rose from ~10 to 20-34 ms at once), a quantile over the last
second of (shown - tick) follows only when half its window has the new delay, and for those frames (0.5-1 s) the
frames were shown 20-47 ms after the time they were predicted for: on a rotation-reprojecting client that is the
head's translation over those ms, seen as misregistration (docs/measurements.md, "late frames"). So, once both
are measured, the estimate is the quantile of the last ``window`` (shown - sent) samples plus the median of the
server's part of the last :data:`RECENT_SERVER_FRAMES` frames sent, which follows a change of cost within a
frame or two and passes over a single slow one.
Before a clock offset and a (shown - tick) sample exist, the frame is aimed at pose time + the M2P estimate
(itself clamped). ``fixed_ms`` (``--lat-ms`` / ``set_lookahead``) fixes the look-ahead from the pose time."""

from __future__ import annotations

import bisect
import math
import statistics
from collections import deque
from dataclasses import dataclass

#: M2P samples outside this range (ms) are refused as implausible (client clock jumps, wrong frame numbers)
PLAUSIBLE_M2P_MS = (0.0, 5000.0)
#: (shown - tick) samples outside this range (ms) are left out of the estimate; slightly negative values are
#: possible when the clock offset is off by up to half a round trip
PLAUSIBLE_TICK_TO_SHOWN_MS = (-500.0, 5000.0)
#: the server's part (sent - tick, ms) is taken as the median of this many latest frames sent
RECENT_SERVER_FRAMES = 3


def _server_part_plausible(tick_to_sent_ms: float) -> bool:
    """A frame's (sent - tick), ms on the server's one clock: finite and not negative (no clock goes back)."""
    return math.isfinite(tick_to_sent_ms) and tick_to_sent_ms >= 0.0


def tick_to_client_ms(tick_server_ms: float, clock_offset_ms: float) -> float:
    """A server time (ms) on the client's clock; ``clock_offset_ms`` = client clock - server clock."""
    return tick_server_ms + clock_offset_ms


def clamp(value: float, lo: float, hi: float) -> float:
    return min(hi, max(lo, value))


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
        self._tick_to_shown = SlidingQuantile(window)
        self._sent_to_shown = SlidingQuantile(window)
        self._tick_to_sent: deque[float] = deque(maxlen=RECENT_SERVER_FRAMES)
        self.refused = 0
        self.tick_samples_refused = 0

    def add(self, m2p_ms: float) -> bool:
        """Take one measured M2P; False (and counted in ``refused``) when it is implausible."""
        lo, hi = PLAUSIBLE_M2P_MS
        if not (math.isfinite(m2p_ms) and lo <= m2p_ms <= hi):
            self.refused += 1
            return False
        self._samples.add(m2p_ms)
        return True

    def add_tick_to_shown(self, tick_to_shown_ms: float, tick_to_sent_ms: float | None = None) -> bool:
        """Take one (shown - tick) sample (ms, client clock) and, when the frame's (sent - tick) is known (ms),
        its (shown - sent); False (counted) when outside the plausible range."""
        lo, hi = PLAUSIBLE_TICK_TO_SHOWN_MS
        if not (math.isfinite(tick_to_shown_ms) and lo <= tick_to_shown_ms <= hi):
            self.tick_samples_refused += 1
            return False
        self._tick_to_shown.add(tick_to_shown_ms)
        if tick_to_sent_ms is not None and _server_part_plausible(tick_to_sent_ms):
            self._sent_to_shown.add(tick_to_shown_ms - tick_to_sent_ms)
        return True

    def add_tick_to_sent(self, tick_to_sent_ms: float) -> None:
        """The server's part of a frame the encoder just took: (sent - tick), ms on the server's clock (a negative
        or non-finite value, which a clock cannot give, is ignored)."""
        if _server_part_plausible(tick_to_sent_ms):
            self._tick_to_sent.append(tick_to_sent_ms)

    def fix(self, lat_ms: float | None) -> None:
        """Fix the look-ahead at ``lat_ms``; None returns to the measured estimate."""
        self.fixed_ms = lat_ms

    @property
    def measured_ms(self) -> float | None:
        """The sliding quantile of the measured M2P, unclamped; None before any sample."""
        return self._samples.quantile(self.quantile)

    @property
    def tick_to_shown_ms(self) -> float | None:
        """The sliding quantile of (shown - tick), unclamped; None before any sample."""
        return self._tick_to_shown.quantile(self.quantile)

    @property
    def delivery_ms(self) -> float | None:
        """The (shown - tick) estimate frames are aimed with: the server's recent part plus the quantile of (shown
        - sent) once both are measured, else the quantile of (shown - tick); None before any sample."""
        rest = self._sent_to_shown.quantile(self.quantile)
        if rest is not None and self._tick_to_sent:
            return statistics.median(self._tick_to_sent) + rest
        return self.tick_to_shown_ms

    @property
    def tick_to_shown_samples(self) -> int:
        """How many (shown - tick) samples the estimate holds now (at most its window)."""
        return len(self._tick_to_shown)

    @property
    def value_ms(self) -> float:
        """The look-ahead from the pose time when there is no tick to aim from: fixed, else the clamped M2P
        estimate, else ``init_ms``."""
        if self.fixed_ms is not None:
            return self.fixed_ms
        measured = self.measured_ms
        base = self.init_ms if measured is None else measured
        return clamp(base, self.min_ms, self.max_ms)

    def for_frame(self, pose_t_ms: float, tick_client_ms: float | None) -> float:
        """The look-ahead (ms) for a frame rendered from the pose at ``pose_t_ms`` (client clock) at the tick
        ``tick_client_ms`` (client clock; None while the clock offset is unknown): ``target - pose_t_ms`` with
        target = tick + the (shown - tick) estimate (:attr:`delivery_ms`), clamped to ``[min_ms, max_ms]``. Fixed,
        or without a tick or a (shown - tick) sample: :attr:`value_ms`."""
        if self.fixed_ms is not None:
            return self.fixed_ms
        delivery = self.delivery_ms
        if tick_client_ms is None or delivery is None:
            return self.value_ms
        return clamp(tick_client_ms + delivery - pose_t_ms, self.min_ms, self.max_ms)

    def summary(self) -> M2PSummary:
        return M2PSummary(self._samples.quantile(0.5), self._samples.quantile(0.95), len(self._samples))

    def tick_to_shown_summary(self) -> M2PSummary:
        q = self._tick_to_shown
        return M2PSummary(q.quantile(0.5), q.quantile(0.95), len(q))
