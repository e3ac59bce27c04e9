"""The sliding M2P estimate (numpy's percentile as the oracle) and the min-RTT clock offset filter."""

from __future__ import annotations

import numpy as np
import pytest

from server.clock import ClockOffsetEstimator
from server.lookahead import LookaheadEstimator, SlidingQuantile


def test_sliding_quantile_matches_numpy_over_a_window():
    rng = np.random.default_rng(1)
    values = rng.gamma(4.0, 10.0, 500)
    sq = SlidingQuantile(window=37)
    for i, v in enumerate(values):
        sq.add(float(v))
        window = values[max(0, i - 36): i + 1]
        for q in (0.0, 0.5, 0.95, 1.0):
            assert sq.quantile(q) == pytest.approx(np.percentile(window, q * 100), rel=1e-12)


def test_lookahead_follows_the_median_within_bounds_and_can_be_fixed():
    la = LookaheadEstimator(min_ms=10, max_ms=120, init_ms=50, window=20)
    assert la.value_ms == 50  # before any measurement
    for _ in range(30):
        la.add(70.0)
    assert la.value_ms == 70
    for v in [300.0] * 9:  # a minority of outliers does not move the median
        la.add(v)
    assert la.value_ms == 70
    for v in [300.0] * 20:
        la.add(v)
    assert la.value_ms == 120  # clamped at the upper bound
    for v in [2.0] * 20:
        la.add(v)
    assert la.value_ms == 10  # and the lower
    la.fix(33.0)
    assert la.value_ms == 33.0
    la.fix(None)
    assert la.value_ms == 10
    assert not la.add(float("nan")) and not la.add(-5.0) and la.refused == 2
    s = la.summary()
    assert s.n == 20 and s.p50_ms == 2.0


def test_clock_offset_prefers_the_fastest_exchange():
    true_offset = 50_000.0
    est = ClockOffsetEstimator(window=8)
    rng = np.random.default_rng(2)
    t = 1000.0
    for i in range(8):
        up, down = 0.2 + rng.exponential(5.0), 0.2 + rng.exponential(5.0)  # queueing delay, asymmetric
        if i == 5:
            up, down = 0.2, 0.2
        client = t + up + true_offset
        est.add(t, client, t + up + down)
        t += 1000.0
    assert est.rtt_ms == pytest.approx(0.4)
    assert est.offset_ms == pytest.approx(true_offset, abs=1e-9)
    assert est.to_server_ms(est.to_client_ms(123.0)) == pytest.approx(123.0)
    with pytest.raises(ValueError, match="before its ping"):
        est.add(10.0, 5.0, 9.0)
