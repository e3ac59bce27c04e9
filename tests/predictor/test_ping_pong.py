"""A recorded trace played back and forth for longer than it lasts (predictor/traces/ping_pong.py, `vvcast replay
--loop`), on a real HoloLens recording."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from predictor.traces.loader import load_trace
from predictor.traces.ping_pong import ping_pong


def test_back_and_forth_covers_the_duration_without_a_jump(hololens_dir: Path) -> None:
    trace = load_trace(hololens_dir / "2.csv")
    span_s = trace.t_s[-1] - trace.t_s[0]
    looped = ping_pong(trace, 3.5 * span_s)
    assert looped.t_s[-1] - looped.t_s[0] >= 3.5 * span_s
    assert np.all(np.diff(looped.t_s) > 0)
    n = len(trace.t_s)
    np.testing.assert_array_equal(looped.position_m[:n], trace.position_m)  # the first leg is the recording
    np.testing.assert_array_equal(looped.position_m[n : 2 * n - 1], trace.position_m[-2::-1])  # then back
    # no step longer than the recording's own longest, in time or in space: the turns are continuous
    assert np.diff(looped.t_s).max() <= np.diff(trace.t_s).max() + 1e-9
    step = np.linalg.norm(np.diff(looped.position_m, axis=0), axis=1).max()
    assert step <= np.linalg.norm(np.diff(trace.position_m, axis=0), axis=1).max() + 1e-12
    assert ping_pong(trace, span_s / 2) is trace  # long enough already


def test_a_single_sample_cannot_be_looped(hololens_dir: Path) -> None:
    trace = load_trace(hololens_dir / "2.csv")
    one = type(trace)("one", trace.t_s[:1], trace.position_m[:1], trace.orientation_xyzw[:1])
    with pytest.raises(ValueError, match="fewer than two samples"):
        ping_pong(one, 10.0)
