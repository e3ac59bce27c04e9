"""The fake headset's display: refreshes every ``period_ms`` from the replay's start, as a headset's display runs.

A decoded frame reaches the viewer's eyes at the first refresh at or after it is ready, and that refresh is what a
client reports as the frame's ``shown`` time (docs/protocol.md: "the display time, not the time the callback ran"):
the server measures M2P from it and predicts the head that far ahead. The seen-picture score samples these same
refreshes (headset/score/capture.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class DisplayClock:
    """Refreshes at ``start_ms + k * period_ms`` (client clock, ms), k = 0, 1, ..."""

    start_ms: float
    period_ms: float

    def __post_init__(self) -> None:
        if not (self.period_ms > 0 and math.isfinite(self.period_ms) and math.isfinite(self.start_ms)):
            raise ValueError(f"a display needs a finite start and a positive period, got {self}")

    @classmethod
    def at_rate(cls, start_ms: float, hz: float) -> DisplayClock:
        return cls(start_ms, 1000.0 / hz)

    def index_at_or_after(self, t_ms: float) -> int:
        """The number ``k`` of the first refresh at or after ``t_ms`` (0 or less before the first; a time within
        rounding of a refresh is on it)."""
        return math.ceil((t_ms - self.start_ms) / self.period_ms - 1e-9)

    def refresh_ms(self, k: int) -> float:
        """When refresh ``k`` happens (ms, the client's clock)."""
        return self.start_ms + k * self.period_ms

    def refresh_at_or_after(self, t_ms: float) -> float:
        """The first refresh at or after ``t_ms``: when a frame ready at ``t_ms`` is seen (``t_ms`` itself before
        the display's first refresh)."""
        if t_ms <= self.start_ms:
            return t_ms
        return self.refresh_ms(self.index_at_or_after(t_ms))


def display_rate_hz(
    asked_hz: float | None, hello_fps: float | None, fps_asked: float | None, welcome_fps: float
) -> float:
    """The display's refresh rate (Hz): the one given (``--display-hz``), else the frame rate the hello asked for,
    else the stream's own."""
    return float(asked_hz or hello_fps or fps_asked or welcome_fps)
