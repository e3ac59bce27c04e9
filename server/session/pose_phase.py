"""Rendering in step with the client's poses: each frame's tick is moved to just after a pose arrives.

A session renders on its own clock (server/stream/video_track.py) from the newest pose it has. When the client
sends poses at the frame rate or a multiple of it (a headset at its display rate; the fake headset at the trace's
60 Hz for a 30 or 60 fps stream), the newest pose is, at a tick of arbitrary phase, anywhere from 0 to one pose
interval old (`stats.pose_age_ms`), all of it motion-to-photon latency and prediction horizon. Ticks that come just
after the poses arrive render younger ones (docs/measurements.md has the ages measured both ways).

:class:`PosePhase` is a phase-locked loop on the pose arrivals (server monotonic time, s): it keeps the last
:data:`WINDOW` arrivals, estimates the pose interval (median gap) and where in that interval the arrivals fall
(their circular mean, then the :data:`ARRIVED_QUANTILE` quantile of their spread around it, since network and
event-loop delays make arrivals late, never early), and tells the track how far to move its next tick (a share
:data:`GAIN` of the phase error, at most :data:`MAX_STEP` of the frame period a tick, so the stream's rate holds).
It locks only when the frame period is a whole multiple (within :data:`RATIO_TOLERANCE`) of the pose interval;
otherwise (a 60 Hz trace streamed at 72 fps) the phase would slide every tick and it leaves the ticks alone.

Pure: no clock of its own; ``pose_arrived`` and ``adjustment_s`` take the times.
"""

from __future__ import annotations

import itertools
import math
import statistics
from collections import deque
from dataclasses import dataclass, field

#: pose arrivals remembered
WINDOW = 32
#: arrivals needed before the loop acts
MIN_ARRIVALS = 8
#: the tick comes when this share of the poses have usually arrived
ARRIVED_QUANTILE = 0.95
#: and this long after (s): the pose message's handling before the render reads it
HANDLING_S = 0.0005
GAIN = 0.1
MAX_STEP = 0.1
RATIO_TOLERANCE = 0.03


@dataclass
class PosePhase:
    """See the module docstring. Times in seconds on one monotonic clock."""

    window: int = WINDOW
    _arrivals: deque[float] = field(init=False)
    #: the last phase error seen (s; + the tick came too early), None when not locked
    last_error_s: float | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        self._arrivals = deque(maxlen=self.window)

    def pose_arrived(self, t_s: float) -> None:
        self._arrivals.append(t_s)

    def pose_interval_s(self) -> float | None:
        """The median gap between the recent arrivals (s), or None with too few."""
        a = self._arrivals
        if len(a) < MIN_ARRIVALS:
            return None
        gap = statistics.median(y - x for x, y in itertools.pairwise(a))
        return gap if gap > 0 else None

    def phase_error_s(self, tick_s: float, period_s: float) -> float | None:
        """How much later than ``tick_s`` the tick should have come (s, within half a pose interval; negative:
        earlier), or None when the poses do not come at the frame rate or a multiple of it."""
        g = self.pose_interval_s()
        if g is None:
            return None
        ratio = period_s / g
        k = round(ratio)
        if k < 1 or abs(ratio - k) > RATIO_TOLERANCE * k:
            return None
        phases = [(t - tick_s) % g for t in self._arrivals]  # where in the pose interval after the tick, s
        angles = [2.0 * math.pi * ph / g for ph in phases]
        mean = math.atan2(sum(map(math.sin, angles)), sum(map(math.cos, angles)))
        centre = (mean / (2.0 * math.pi)) * g  # the arrivals' mean phase after a tick, in (-g/2, g/2]
        spread = sorted(_wrap(ph - centre, g) for ph in phases)
        late = spread[min(len(spread) - 1, int(ARRIVED_QUANTILE * len(spread)))]
        return _wrap(centre + late + HANDLING_S, g)

    def adjustment_s(self, tick_s: float, period_s: float) -> float:
        """How far to move the tick after ``tick_s`` (s, + later): a share of the phase error, bounded."""
        error = self.phase_error_s(tick_s, period_s)
        self.last_error_s = error
        if error is None:
            return 0.0
        step = MAX_STEP * period_s
        return max(-step, min(step, GAIN * error))


def _wrap(x: float, g: float) -> float:
    """``x`` into [-g/2, g/2)."""
    return (x + g / 2.0) % g - g / 2.0
