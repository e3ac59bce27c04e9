"""The fake headset's display clock (headset/display.py): a frame ready between two refreshes is seen at the
second, one ready on a refresh at that refresh, one before the display's start when it is ready; refreshes numbered
as the score samples them."""

from __future__ import annotations

import pytest

from headset.display import DisplayClock, display_rate_hz


def test_a_frame_is_seen_at_the_first_refresh_once_ready() -> None:
    display = DisplayClock.at_rate(1000.0, 60.0)
    period = 1000.0 / 60.0
    assert display.refresh_at_or_after(1000.0 + 0.2 * period) == pytest.approx(1000.0 + period)
    assert display.refresh_at_or_after(1000.0 + 3 * period) == pytest.approx(1000.0 + 3 * period)  # on a refresh
    assert display.refresh_at_or_after(1000.0 + 3 * period + 1e-3) == pytest.approx(1000.0 + 4 * period)
    assert display.refresh_at_or_after(990.0) == 990.0  # before the first refresh
    waits = [display.refresh_at_or_after(1000.0 + t) - (1000.0 + t) for t in range(1, 200)]
    assert min(waits) >= 0 and max(waits) < period


def test_refreshes_are_numbered_from_the_start_as_the_score_samples_them() -> None:
    """The score's capture (headset/score/capture.py) samples refresh numbers: a frame shown at ``t`` is first on
    refresh ``index_at_or_after(t)`` (on it when ``t`` is a refresh, to rounding), which happens at the time
    ``refresh_at_or_after`` gives."""
    display = DisplayClock.at_rate(1000.0, 72.0)
    period = 1000.0 / 72.0
    assert display.index_at_or_after(1000.0) == 0 and display.refresh_ms(0) == 1000.0
    assert display.index_at_or_after(1000.0 + 5 * period) == 5  # 5 periods of 13.888... ms, rounded: still 5
    assert display.index_at_or_after(1000.0 + 5 * period + 1e-3) == 6
    assert display.index_at_or_after(1000.0 - 0.5 * period) == 0 and display.index_at_or_after(980.0) == -1
    for t in (1003.0, 1100.0, 1234.5, 1000.0 + 40 * period):
        assert display.refresh_ms(display.index_at_or_after(t)) == display.refresh_at_or_after(t)


def test_the_rate_and_bad_clocks() -> None:
    assert display_rate_hz(90.0, 72.0, 60.0, 30.0) == 90.0
    assert display_rate_hz(None, 72.0, 60.0, 30.0) == 72.0
    assert display_rate_hz(None, None, 60.0, 30.0) == 60.0
    assert display_rate_hz(None, None, None, 30.0) == 30.0
    for bad in ((0.0, 0.0), (0.0, -1.0), (float("nan"), 10.0)):
        with pytest.raises(ValueError, match="positive period"):
            DisplayClock(*bad)
