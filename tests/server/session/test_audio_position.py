"""Where in the content the sound sent now must be (server/session/audio.py content_position): silent until the
session knows when its frames are shown, then the frames' clock less the tick -> shown delay plus the sound's
own path delay."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from server.config import ServerConfig
from server.session.audio import SETTLE_SHOWN_SAMPLES, SETTLE_WAIT_S, content_position
from server.session.lookahead import LookaheadEstimator, SlidingQuantile


def _session(audio_delay_ms: float = 100.0) -> SimpleNamespace:
    return SimpleNamespace(
        hello=SimpleNamespace(audio_delay_ms=audio_delay_ms),
        config=ServerConfig(),
        first_tick_s=None,
        lookahead=LookaheadEstimator(window=60),
        render_lag=SlidingQuantile(60),
    )


def test_silent_until_the_shown_reports_settle_then_on_the_frames_clock() -> None:
    session = _session()
    position = content_position(session)
    assert position(10.0) is None  # no frame yet
    session.first_tick_s = 10.0
    session.render_lag.add(5.0)
    for _ in range(SETTLE_SHOWN_SAMPLES - 1):
        session.lookahead.add_tick_to_shown(45.0)
    assert position(10.5) is None  # one report short, and not yet SETTLE_WAIT_S after the first tick
    session.lookahead.add_tick_to_shown(45.0)
    # content time now less render lag and tick -> shown (50 ms), plus the sound's 100 ms path
    assert position(11.0) == pytest.approx(1.0 - 0.050 + 0.100)


def test_a_client_that_never_reports_shown_hears_sound_after_the_wait() -> None:
    session = _session(audio_delay_ms=80.0)
    position = content_position(session)
    session.first_tick_s = 0.0
    assert position(SETTLE_WAIT_S - 0.01) is None
    init_ms = session.lookahead.value_ms  # the look-ahead's starting value stands in for tick -> shown
    assert position(SETTLE_WAIT_S + 1.0) == pytest.approx(SETTLE_WAIT_S + 1.0 - init_ms / 1000.0 + 0.080)
