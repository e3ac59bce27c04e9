"""The fake headset's clocks: its own (``time.monotonic()`` in ms) and the mapping of the trace's time onto it.

A pose recorded at trace time ``t_s`` is sent at, and stamped with, client time
``client_start_ms + (t_s - trace_start_s) * 1000``; a frame shown at client time ``c`` is compared with the trace
interpolated at the inverse mapping."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np


def client_clock_ms() -> float:
    """The replay client's clock: ``time.monotonic()`` in milliseconds."""
    return time.monotonic() * 1000.0


@dataclass(frozen=True)
class TraceClock:
    """Maps trace time (s, the trace's own clock) to client time (ms) and back.

    Attributes:
        trace_start_s: the trace time that maps to ``client_start_ms``.
        client_start_ms: client clock (ms) at which the replay's first pose is measured.
    """

    trace_start_s: float
    client_start_ms: float

    def client_ms(self, trace_t_s: float) -> float:
        """Client time (ms) of trace time ``trace_t_s`` (s)."""
        return self.client_start_ms + (trace_t_s - self.trace_start_s) * 1000.0

    def trace_s(self, client_t_ms: float) -> float:
        """Trace time (s) of client time ``client_t_ms`` (ms)."""
        return self.trace_start_s + (client_t_ms - self.client_start_ms) / 1000.0


def pose_schedule(t_s: np.ndarray, start_s: float = 0.0, duration_s: float | None = None) -> np.ndarray:
    """Indices of the trace samples to replay: from ``start_s`` s after the first sample, for ``duration_s``.

    Samples whose time does not increase over the previous kept one are left out (equal timestamps carry no
    new information). Raises ``ValueError`` when nothing is left or the arguments are out of range.
    """
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise ValueError("the trace has no samples")
    if not math.isfinite(start_s) or start_s < 0:
        raise ValueError(f"start {start_s} s must be a finite number >= 0")
    if duration_s is not None and (not math.isfinite(duration_s) or duration_s <= 0):
        raise ValueError(f"duration {duration_s} s must be a finite number > 0")
    t0 = t[0] + start_s
    t1 = math.inf if duration_s is None else t0 + duration_s
    keep: list[int] = []
    last = -math.inf
    for i in np.flatnonzero((t >= t0) & (t <= t1)):
        if t[i] > last:
            keep.append(int(i))
            last = t[i]
    if not keep:
        span = t[-1] - t[0]
        raise ValueError(f"no trace samples from {start_s} s on (the trace spans {span:.3f} s)")
    return np.asarray(keep, dtype=int)
