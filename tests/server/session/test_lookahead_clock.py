"""The sliding M2P estimate (numpy's percentile as the oracle) and the min-RTT clock offset filter."""

from __future__ import annotations

import numpy as np
import pytest

from server.session.clock import ClockOffsetEstimator
from server.session.lookahead import LookaheadEstimator, SlidingQuantile, tick_to_client_ms


def test_sliding_quantile_matches_numpy_over_a_window():
    rng = np.random.default_rng(1)
    values = rng.gamma(4.0, 10.0, 500)
    sq = SlidingQuantile(window=37)
    for i, v in enumerate(values):
        sq.add(float(v))
        window = values[max(0, i - 36) : i + 1]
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


def test_frame_lookahead_falls_back_to_the_m2p_estimate_until_a_tick_can_be_aimed_from():
    la = LookaheadEstimator(min_ms=0, max_ms=250, init_ms=50, window=20)
    assert la.for_frame(1000.0, None) == 50  # nothing measured: init_ms from the pose time
    assert la.for_frame(1000.0, 1010.0) == 50  # a clock offset but no (shown - tick) yet
    for _ in range(5):
        la.add(64.0)
    assert la.for_frame(1000.0, 1010.0) == 64  # the M2P median
    la.add_tick_to_shown(40.0)
    assert la.for_frame(1000.0, None) == 64  # still no tick on the client clock: the M2P median
    assert la.for_frame(1000.0, 1010.0) == pytest.approx(50.0)  # 10 ms old pose + 40 ms tick -> shown


def test_frame_lookahead_aims_at_tick_plus_the_median_delay_within_bounds_and_fixed_wins():
    la = LookaheadEstimator(min_ms=5, max_ms=100, window=9)
    for v in (30.0, 31.0, 29.0, 30.0, 500.0, 30.0, 28.0, 32.0, -900.0):  # one slow, one impossible sample
        la.add_tick_to_shown(v)
    assert la.tick_samples_refused == 1 and la.tick_to_shown_ms == 30.0  # the median ignores the slow one
    for age in (0.0, 4.2, 16.6):
        assert la.for_frame(2000.0 - age, 2000.0) == pytest.approx(30.0 + age)  # target = tick + 30 in all
    assert la.for_frame(2000.0, 1900.0) == 5  # pose "after" the target (clock error): the lower bound
    assert la.for_frame(1000.0, 2000.0) == 100  # a pose 1 s old: the upper bound
    la.fix(20.0)
    assert la.for_frame(1990.0, 2000.0) == 20.0  # --lat-ms: fixed from the pose time
    la.fix(None)
    assert la.for_frame(1990.0, 2000.0) == pytest.approx(40.0)
    s = la.tick_to_shown_summary()
    assert s.n == 8 and s.p50_ms == 30.0
    assert not la.add_tick_to_shown(float("inf")) and la.tick_samples_refused == 2


def test_tick_moves_to_the_client_clock_with_the_ping_pong_offset():
    """A client clock 50 s ahead of the server's: a ping/pong gives the offset, a frame whose render started at
    server time T and was shown at client time T + 50 s + 40 ms is a 40 ms sample, and the next frame (pose 7 ms
    old at its tick) is aimed 47 ms past its pose, at tick + 40 ms. With the offset's sign wrong it would be
    100 s off and clamped."""
    ahead_ms = 50_000.0
    clock = ClockOffsetEstimator()
    clock.add(1000.0, 1000.25 + ahead_ms, 1000.5)
    assert clock.offset_ms == pytest.approx(ahead_ms)
    la = LookaheadEstimator(min_ms=0, max_ms=250, window=10)
    tick = 2000.0
    assert tick_to_client_ms(tick, clock.offset_ms) == clock.to_client_ms(tick)
    la.add_tick_to_shown(tick + ahead_ms + 40.0 - tick_to_client_ms(tick, clock.offset_ms))
    assert la.tick_to_shown_ms == pytest.approx(40.0)
    tick2 = 2033.3
    pose_t = tick2 + ahead_ms - 7.0
    lookahead = la.for_frame(pose_t, tick_to_client_ms(tick2, clock.offset_ms))
    assert lookahead == pytest.approx(47.0)
    assert pose_t + lookahead == pytest.approx(tick2 + ahead_ms + 40.0)


def test_aiming_from_the_tick_removes_the_pose_age_jitter():
    """Simulated loop: ~60 Hz poses (the headset's clock, drifting against the server's), 30 fps ticks, shown
    40 ms (+-2 ms) after the tick.
    Aiming from the pose time with the M2P median misses the shown time by the pose's age (0-17 ms, spread
    ~5 ms); aiming from the tick misses only by the delivery noise."""
    rng = np.random.default_rng(3)
    offset = -12_345.0  # client - server
    la = LookaheadEstimator(min_ms=0, max_ms=250, window=60)
    old = LookaheadEstimator(min_ms=0, max_ms=250, window=60)
    miss_new, miss_old = [], []
    for k in range(600):
        tick_server = 1000.0 + k * 1000.0 / 30.0
        tick_client = tick_to_client_ms(tick_server, offset)
        pose_period = 1000.0 / 59.94
        pose_t = np.floor((tick_client - 3.1) / pose_period) * pose_period + 3.1  # the newest pose
        shown = tick_client + 40.0 + rng.normal(0.0, 2.0)
        if k >= 60:
            miss_new.append(pose_t + la.for_frame(pose_t, tick_client) - shown)
            miss_old.append(pose_t + old.for_frame(pose_t, None) - shown)
        la.add(shown - pose_t)
        old.add(shown - pose_t)
        la.add_tick_to_shown(shown - tick_client)
    assert abs(np.mean(miss_new)) < 1.0 and np.std(miss_new) < 2.5
    assert np.std(miss_old) > 2.0 * np.std(miss_new)


def _misses(split: bool, step_at: int = 200, frames: int = 400, report_delay: int = 3) -> list[float]:
    """Simulated 60 fps loop whose render cost steps up at frame ``step_at`` (the server's part, sent - tick, from
    10 to 30 ms) while the rest (shown - sent) stays 20 +- 1 ms; each frame's ``shown`` reaches the server
    ``report_delay`` frames later. The miss (shown - target, ms) of every frame from frame 100 on."""
    rng = np.random.default_rng(5)
    la = LookaheadEstimator(min_ms=0, max_ms=250, window=60)
    pending: list[tuple[int, float, float, float]] = []
    misses = []
    for k in range(frames):
        tick = 1000.0 + k * 1000.0 / 60.0
        pose_t = tick - 5.0
        target = pose_t + la.for_frame(pose_t, tick)
        server_part = 10.0 if k < step_at else 30.0
        sent = tick + server_part
        shown = sent + 20.0 + rng.normal(0.0, 1.0)
        if split:
            la.add_tick_to_sent(sent - tick)
        pending.append((k, tick, sent, shown))
        while pending and pending[0][0] <= k - report_delay:
            _, t0, s0, sh0 = pending.pop(0)
            la.add_tick_to_shown(sh0 - t0, s0 - t0 if split else None)
        if k >= 100:
            misses.append(shown - target)
    return misses


def test_the_servers_own_part_moves_the_aim_within_frames_of_a_change_in_cost():
    """A render cost that steps up by 20 ms: aimed with the (shown - tick) median alone, the frames are shown ~20
    ms after their target for about half the window (30 frames, half a second); with the server's own part taken
    from the frames just sent, only the frames already planned when the change came are late."""
    split, alone = _misses(True), _misses(False)
    after_split, after_alone = split[100:], alone[100:]  # frame 200 on
    assert sum(m > 10.0 for m in after_split) <= 3 and sum(m > 10.0 for m in after_alone) >= 25
    assert abs(float(np.mean(after_split[10:]))) < 1.0  # after the change, on time again
    # before it both aim alike, on time (the sum of the two medians is the median of the sum)
    for before in (split[:100], alone[:100]):
        assert abs(float(np.mean(before))) < 0.5 and max(abs(m) for m in before) < 5.0


def test_a_single_slow_frame_does_not_move_the_servers_part():
    la = LookaheadEstimator(min_ms=0, max_ms=250, window=20)
    for _ in range(10):
        la.add_tick_to_shown(30.0, 10.0)  # 10 ms the server's, 20 the rest
        la.add_tick_to_sent(10.0)
    assert la.delivery_ms == pytest.approx(30.0)
    la.add_tick_to_sent(80.0)  # one frame held up (a collection, a preempted thread)
    assert la.delivery_ms == pytest.approx(30.0)  # the median of the last three
    la.add_tick_to_sent(30.0)
    la.add_tick_to_sent(30.0)  # the cost has changed
    assert la.delivery_ms == pytest.approx(50.0)
    la.add_tick_to_sent(-1.0)  # no clock goes back: ignored
    la.add_tick_to_sent(float("nan"))
    assert la.delivery_ms == pytest.approx(50.0)


def test_without_the_servers_part_the_aim_is_the_shown_minus_tick_quantile():
    la = LookaheadEstimator(min_ms=0, max_ms=250, window=20)
    for v in (40.0, 42.0, 38.0):
        la.add_tick_to_shown(v)  # a frame's sent time unknown: no (shown - sent) sample
    la.add_tick_to_sent(12.0)
    assert la.delivery_ms == la.tick_to_shown_ms == 40.0
    la.add_tick_to_shown(40.0, 12.0)
    assert la.delivery_ms == pytest.approx(12.0 + 28.0)
