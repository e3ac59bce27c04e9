"""The quality controller's decisions (server/stream/quality.py) from fake render/encode timings and network
reports: it steps the scale down when frames do not keep up, the frame rate only at the smallest scale, steps
back up when there is room, and moves the bitrate with loss, queueing and the receiver's estimate."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from server.stream.quality import (
    MIN_SCALE,
    NetworkReport,
    QualityController,
    fps_levels,
    frame_size,
)


def controller(**kw):
    args = dict(
        full_width=4128, full_height=2208, views=2, asked_fps=72.0, bitrate_range_kbps=(300, 30000), start_kbps=2500
    )
    args.update(kw)
    return QualityController(**args)


def feed(q, render_ms, encode_ms, fps_sent, seconds=1.0, net=None):
    for _ in range(max(1, round(fps_sent * seconds))):
        q.frame_rendered(render_ms)
        q.frame_sent(encode_ms)
    return q.decide(seconds, net)


def run(q, cost_ms_at_full, intervals, net=None):
    """A fake box whose render time is proportional to the pixels (and fps sent follows what it can do)."""
    for _ in range(intervals):
        s = q.state
        render = cost_ms_at_full * (s.width * s.height) / (q.full_width * q.full_height)
        fps = min(s.fps, 1000.0 / render)
        feed(q, render, render * 0.5, fps, net=net)
    return q.state


def test_frame_size_keeps_eyes_even_and_blocks_of_8():
    w, h = frame_size(4128, 2208, 0.37, 2)
    assert w % 16 == 0 and h % 8 == 0 and w <= 4128 * 0.37 and h <= 2208 * 0.37
    assert fps_levels(72.0) == [72.0, 54.0, 36.0]


def test_start_fits_the_servers_largest_frame():
    q = controller(max_size=(3840, 2160))
    assert q.state.width <= 3840 and q.state.height <= 2160 and q.state.scale < 1.0
    assert "fit" in q.state.reason


def test_overloaded_box_steps_scale_down_and_keeps_the_frame_rate():
    q = controller()
    s = run(q, cost_ms_at_full=100.0, intervals=30)  # 100 ms a full frame: needs ~1/8 of the pixels at 72 Hz
    assert s.fps == 72.0 and s.scale < 1.0
    period = 1000.0 / 72
    assert 100.0 * s.scale**2 <= 0.85 * period  # it holds the rate at the size it chose
    assert 100.0 * (s.scale * 1.3) ** 2 > 0.55 * period  # and did not go far below what it could hold
    assert s.reason.startswith(("down", "up"))


def test_one_slow_interval_is_not_enough_and_warmup_is_ignored():
    q = controller()
    for _ in range(3):
        feed(q, 20.0, 10.0, 50)  # warm-up intervals: no change
    assert q.state.scale == 1.0
    feed(q, 20.0, 10.0, 50)  # first over-budget intervals: not yet
    feed(q, 20.0, 10.0, 50)
    assert q.state.scale == 1.0
    feed(q, 20.0, 10.0, 50)
    assert q.state.scale < 1.0 and q.state.changes == 1


def test_a_severe_shortfall_is_acted_on_after_two_intervals_not_one():
    """Under 60 % of the rate with frames over 1.5 periods long is no passing stall: two such intervals after the
    first are enough; one alone is not."""
    q = controller()
    feed(q, 100.0, 10.0, 10)  # the first interval is left out
    feed(q, 100.0, 10.0, 10)
    feed(q, 5.0, 2.0, 72)  # it passed
    feed(q, 100.0, 10.0, 10)
    assert q.state.scale == 1.0
    feed(q, 100.0, 10.0, 10)
    assert q.state.scale < 1.0 and q.state.changes == 1


def test_a_hopelessly_slow_start_comes_down_within_seconds():
    q = controller()
    second = 0
    while second < 30:
        second += 1
        s = q.state
        render = 1500.0 * (s.width * s.height) / (q.full_width * q.full_height)  # 1.5 s a full frame
        feed(q, render, render * 0.5, min(s.fps, 1000.0 / render))
        if q.state.scale <= 0.3:
            break
    assert second <= 6, (second, q.state)  # 11 s before severe shortfalls were acted on sooner


def test_frame_rate_steps_down_only_at_the_smallest_scale():
    q = controller()
    s = run(q, cost_ms_at_full=5000.0, intervals=60)  # hopeless: even the smallest scale cannot hold 72
    assert s.scale == pytest.approx(MIN_SCALE) and s.fps < 72.0


def test_room_to_spare_steps_back_up_to_what_was_asked_never_above():
    q = controller(full_width=1280, full_height=480, asked_fps=30.0)
    run(q, cost_ms_at_full=200.0, intervals=20)
    assert q.state.scale < 1.0
    s = run(q, cost_ms_at_full=2.0, intervals=150)  # the load went away (its peak is kept for PEAK_WINDOW)
    assert s.scale == pytest.approx(1.0) and s.fps == 30.0 and (s.width, s.height) == (1280, 480)


def test_no_adapt_never_moves():
    q = controller(adapt=False)
    s = run(q, cost_ms_at_full=500.0, intervals=10, net=NetworkReport(loss_fraction=0.5, rtt_ms=500.0))
    assert (s.scale, s.fps, s.bitrate_kbps, s.changes) == (1.0, 72.0, 2500, 0)


def test_bitrate_ramps_without_loss_and_backs_off_with_loss_and_queueing():
    q = controller(full_width=1280, full_height=720, views=1, asked_fps=60.0)
    for _ in range(20):
        feed(q, 5.0, 2.0, 60, net=NetworkReport(loss_fraction=0.0, rtt_ms=2.0))
    high = q.state.bitrate_kbps
    assert high > 2500 * 1.5  # ramped (8 % an interval, under aiortc's 10 % restart threshold)
    feed(q, 5.0, 2.0, 60, net=NetworkReport(loss_fraction=0.3, rtt_ms=2.0))
    assert q.state.bitrate_kbps < high * 0.95 and "loss" in q.state.reason  # smoothed: 15 % -> 7.5 % off
    before = q.state.bitrate_kbps
    feed(q, 5.0, 2.0, 60, net=NetworkReport(loss_fraction=0.0, rtt_ms=150.0))
    assert q.state.bitrate_kbps < before and "queue" in q.state.reason
    before = q.state.bitrate_kbps
    feed(q, 5.0, 2.0, 60, net=NetworkReport(loss_fraction=0.05, rtt_ms=2.0))  # 2-10 %: hold
    assert q.state.bitrate_kbps == before


def test_an_encoder_that_undershoots_is_not_taken_for_the_links_capacity():
    """2 % random loss with spikes, the encoder sending a third of its target: the target holds, not a spiral."""
    q = controller(full_width=640, full_height=480, views=1, asked_fps=30.0)
    for i in range(30):
        loss = 0.15 if i % 7 == 0 else 0.02
        feed(q, 5.0, 2.0, 30, net=NetworkReport(sent_kbps=q.state.bitrate_kbps / 3, loss_fraction=loss, rtt_ms=2.0))
    assert q.state.bitrate_kbps >= 2000, q.state


def test_a_capped_link_settles_under_the_cap():
    """A 3 Mbit/s bottleneck: loss whenever more is sent; the target must end and stay under it."""
    q = controller(full_width=1280, full_height=720, views=1, asked_fps=60.0, start_kbps=8000)
    history = []
    for _ in range(15):
        rate = q.state.bitrate_kbps
        loss = max(0.0, 1.0 - 3000.0 / rate)
        feed(q, 5.0, 2.0, 60, net=NetworkReport(sent_kbps=rate, loss_fraction=loss, rtt_ms=2.0 + 100.0 * loss))
        history.append(q.state.bitrate_kbps)
    assert history[4] < 3000 and max(history[5:]) < 3000 * 1.1


def test_a_cut_by_the_receivers_estimate_is_remembered_as_the_capacity():
    """A 3 Mbit/s bottleneck found by the receiver's estimate (loss 2-10 %, REMB under what is sent): afterwards the
    target ramps only slowly near that estimate, not 8 % a second back past the cap (as it did: 17 s to settle)."""
    q = controller(full_width=1280, full_height=720, views=1, asked_fps=60.0, start_kbps=3400)
    for _ in range(2):
        feed(q, 5.0, 2.0, 60, net=NetworkReport(remb_kbps=2000.0, sent_kbps=3300.0, loss_fraction=0.06, rtt_ms=2.0))
    assert q.state.bitrate_kbps == 2000 and "receiver" in q.state.reason
    targets = []
    for _ in range(15):  # the encoder sends its target, nothing lost
        rate = q.state.bitrate_kbps
        feed(q, 5.0, 2.0, 60, net=NetworkReport(remb_kbps=rate * 1.05, sent_kbps=rate, loss_fraction=0.0, rtt_ms=2.0))
        targets.append(q.state.bitrate_kbps)
    assert max(targets) < 2000 * 1.2 < 3000, targets


def test_the_target_does_not_run_far_ahead_of_what_is_sent():
    """An encoder sending 60 % of its target (not application-limited, not proving the link either): the target
    climbs no further than 1.5x what was sent (+ 10 kbit/s), as libwebrtc's AIMD."""
    q = controller(full_width=1280, full_height=720, views=1, asked_fps=60.0, start_kbps=2000)
    for _ in range(20):
        sent = 0.6 * q.state.bitrate_kbps
        feed(q, 5.0, 2.0, 60, net=NetworkReport(sent_kbps=sent, loss_fraction=0.0, rtt_ms=2.0))
        assert q.state.bitrate_kbps <= max(2000, 1.5 * sent + 10)
    for _ in range(5):  # sending all of it again: the ramp resumes
        feed(q, 5.0, 2.0, 60, net=NetworkReport(sent_kbps=q.state.bitrate_kbps, loss_fraction=0.0, rtt_ms=2.0))
    assert q.state.bitrate_kbps > 2000 * 1.3


def test_a_capped_link_with_an_undershooting_encoder_stays_under_the_cap():
    """The 3 Mbit/s cap as benchmarks/network.py saw it after x264's faster preset: the encoder sends 55-95 % of its
    target (content-dependent), more than the cap is lost, the receiver's estimate is what arrives. Once the first
    cut has found the cap, what is sent stays under it (before the fix it went over again 14 s later)."""
    import random

    for seed in range(5):
        rng = random.Random(seed)
        q = controller(full_width=1392, full_height=448, views=2, asked_fps=60.0, start_kbps=2700)
        over_after_cut, cut = [], False
        for _ in range(90):
            target = q.state.bitrate_kbps
            sent = target * rng.uniform(0.55, 0.95)
            loss = max(0.0, 1.0 - 3000.0 / sent)
            arrived = sent * (1.0 - loss)
            feed(q, 5.0, 2.0, 60, net=NetworkReport(remb_kbps=arrived, sent_kbps=sent, loss_fraction=loss, rtt_ms=2.0))
            if cut:
                over_after_cut.append(sent > 3000)
            cut = cut or q.state.bitrate_kbps < target
        assert cut and not any(over_after_cut), (seed, over_after_cut)


def test_receiver_estimate_binds_only_when_less_arrives_than_is_sent():
    q = controller(full_width=1280, full_height=720, views=1, asked_fps=60.0)
    feed(q, 5.0, 2.0, 60, net=NetworkReport(remb_kbps=900.0, sent_kbps=950.0, loss_fraction=0.0))
    assert q.state.bitrate_kbps >= 2500  # the encoder undershoots: REMB tracks it, not a bottleneck (held)
    feed(q, 5.0, 2.0, 60, net=NetworkReport(remb_kbps=1200.0, sent_kbps=2600.0, loss_fraction=0.0))
    assert q.state.bitrate_kbps > 1200  # no loss, no queue: aiortc's estimate alone does not bind
    for _ in range(2):  # the smoothed loss reaches 2 %
        feed(q, 5.0, 2.0, 60, net=NetworkReport(remb_kbps=1200.0, sent_kbps=2600.0, loss_fraction=0.03))
    assert q.state.bitrate_kbps == 1200 and "receiver" in q.state.reason


def test_state_and_reasons_are_in_the_json():
    q = controller()
    run(q, cost_ms_at_full=200.0, intervals=5)
    out = q.to_json()
    assert {
        "scale",
        "width",
        "height",
        "fps",
        "bitrate_kbps",
        "reason",
        "changes",
        "adapt",
        "asked",
        "measured",
    } <= set(out)
    assert out["asked"]["fps"] == 72.0 and out["measured"]["load"] > 0
    assert out["measured"]["peak_load"] >= out["measured"]["load"]


def test_the_smallest_frame_still_carries_the_tag():
    import numpy as np

    from server.protocol import frametag

    for full, views in (((640, 480), 1), ((2880, 936), 2), ((4128, 2208), 2)):
        w, h = frame_size(*full, MIN_SCALE, views)
        assert frametag.fits(np.zeros((h, w, 3), np.uint8)), (full, w, h)


def test_still_content_does_not_ramp_the_target():
    """Application-limited: the encoder sends 30 kbit/s of a still scene whatever the target; the target holds
    (a ramp would go past a bottleneck untested), and ramps again once the encoder uses it."""
    q = controller(full_width=1280, full_height=720, views=1, asked_fps=60.0)
    for _ in range(10):
        feed(q, 5.0, 2.0, 60, net=NetworkReport(sent_kbps=30.0, loss_fraction=0.0, rtt_ms=2.0))
    assert q.state.bitrate_kbps == 2500
    for _ in range(3):
        feed(q, 5.0, 2.0, 60, net=NetworkReport(sent_kbps=q.state.bitrate_kbps, loss_fraction=0.0, rtt_ms=2.0))
    assert q.state.bitrate_kbps > 2500 * 1.2


def _content_cycles(q, quiet_ms_at_full: float, busy_factor: float, cycles: int, phase: int = 12):
    """A fake box whose frame cost follows the content: ``phase`` quiet intervals, then ``phase`` busy ones at
    ``busy_factor`` times the cost, ``cycles`` times. Returns, per cycle, the intervals that fell behind (fewer
    frames sent than asked) and the size or rate changes."""
    out = []
    for _ in range(cycles):
        behind, changes = 0, q.state.changes
        for busy in (False, True):
            for _ in range(phase):
                s = q.state
                render = quiet_ms_at_full * (busy_factor if busy else 1.0) * (s.width * s.height)
                render /= q.full_width * q.full_height
                fps = min(s.fps, 1000.0 / render)
                behind += fps < 0.93 * s.fps
                feed(q, render, render * 0.5, fps)
        out.append((behind, q.state.changes - changes))
    return out


def test_a_busy_stretch_of_content_is_remembered(monkeypatch):
    """Content whose frames cost 3x as much every other 12 s (the demo figure filling the view): with the peak
    remembered the controller settles where the busy stretches fit and stops falling behind in them; forgetting
    it at once (the reference) it climbs back in every quiet stretch and falls behind again in every busy one."""
    import server.stream.quality as quality

    remembered = _content_cycles(controller(), 40.0, 3.0, cycles=6)
    monkeypatch.setattr(quality, "PEAK_WINDOW", 1)
    forgotten = _content_cycles(controller(), 40.0, 3.0, cycles=6)
    late_remembered = sum(b for b, _ in remembered[2:])
    late_forgotten = sum(b for b, _ in forgotten[2:])
    assert late_forgotten >= 8, forgotten  # the reference keeps falling behind
    assert late_remembered <= late_forgotten / 4, (remembered, forgotten)
    assert sum(c for _, c in remembered[2:]) < sum(c for _, c in forgotten[2:])


def test_a_remembered_peak_fades():
    """Once the busy content is gone for good, the stream climbs back to what was asked (the peak is remembered
    for PEAK_WINDOW intervals)."""
    q = controller(full_width=1280, full_height=480, asked_fps=30.0)
    _content_cycles(q, 40.0, 4.0, cycles=2)
    low = q.state.scale
    assert low < 1.0
    s = run(q, cost_ms_at_full=2.0, intervals=150)
    assert s.scale == pytest.approx(1.0), (low, s)


def test_the_step_decides_what_the_session_changes():
    """The decision names what the session must change (size, rate) and counts the change; the bitrate target comes
    every step. A real controller, fed an overload until it steps down, then an idle box until it steps up."""
    import asyncio

    from server.stream.session_quality import QualityDecision, decision, quality_step

    q = controller(full_width=1280, full_height=480, asked_fps=30.0)
    start = q.state
    same = decision(start, start)
    assert same == QualityDecision(start) and same.bitrate_kbps == start.bitrate_kbps
    steps = []
    for _ in range(12):
        for _ in range(30):
            q.frame_rendered(100.0)
            q.frame_sent(50.0)
        steps.append(asyncio.run(quality_step(q, 1.0, None, None)))  # no peer connection yet: no network report
    down = [d for d in steps if d.change is not None]
    assert down and down[0].change == "down" and down[0].fps is None
    assert down[0].size == (down[0].state.width, down[0].state.height) and down[0].size != (start.width, start.height)
    assert all(d.size is None and d.fps is None for d in steps if d.change is None)
    assert all(d.bitrate_kbps == d.state.bitrate_kbps for d in steps)
    smaller = q.state
    rate_down = replace(
        smaller, fps=22.5, reason="down: 10 of 30 fps at the smallest scale", changes=smaller.changes + 1
    )
    assert decision(smaller, rate_down) == QualityDecision(rate_down, None, 22.5, "down")
    up = replace(
        smaller, scale=smaller.scale * 1.1, width=smaller.width + 16, reason="up: load 20%", changes=smaller.changes + 1
    )
    assert decision(smaller, up) == QualityDecision(up, (up.width, up.height), None, "up")


# ----- prefer "resolution": the frame rate gives way first, down to half the rate asked for -----


def test_preferring_resolution_gives_the_frame_rate_first_down_to_half():
    """The box that holds about 1/8 of the pixels at 72 Hz: preferring the resolution, the stream goes to 39.6 fps
    (the lowest level, just over half the rate) and a scale about sqrt(1.8) larger than the frame-rate-first one."""
    by_rate = run(controller(), cost_ms_at_full=100.0, intervals=40)
    q = controller(prefer="resolution")
    s = run(q, cost_ms_at_full=100.0, intervals=40)
    assert by_rate.fps == 72.0
    assert s.fps == 39.6  # never under half the asked rate, with a margin
    assert s.scale > 1.2 * by_rate.scale, (s.scale, by_rate.scale)
    period = 1000.0 / 39.6
    assert 100.0 * s.scale**2 <= 0.85 * period  # it holds the rate at the size it chose
    assert "fps" in s.reason or "scale" in s.reason
    assert q.to_json()["prefer"] == "resolution"


def test_preferring_resolution_a_small_overload_costs_frame_rate_not_pixels():
    q = controller(full_width=1280, full_height=480, asked_fps=60.0, prefer="resolution")
    s = run(q, cost_ms_at_full=16.0, intervals=20)  # 16 ms a full frame: over 85 % of 16.7 ms, under it at 45
    assert (s.scale, s.fps) == (1.0, 45.0)


def test_preferring_resolution_room_to_spare_raises_the_scale_then_the_rate():
    q = controller(full_width=1280, full_height=480, asked_fps=30.0, prefer="resolution")
    run(q, cost_ms_at_full=400.0, intervals=30)
    assert q.state.fps == 22.5 and q.state.scale < 1.0  # 30 fps asked: levels 30, 22.5 (16.5 is under FPS_FLOOR)
    s = run(q, cost_ms_at_full=2.0, intervals=200)  # the load went away (its peak is kept for PEAK_WINDOW)
    assert s.scale == pytest.approx(1.0) and s.fps == 30.0


def test_an_unknown_preference_is_refused():
    with pytest.raises(ValueError, match="prefer 'speed'"):
        controller(prefer="speed")


def test_content_boxes_smaller_than_their_budget_step_down_from_the_pixels_they_render():
    """A frame at one video pixel per eye pixel that uses a third of the budget: the step takes the frame down by the
    overload, not the unused budget (from which the first step lowered the frame by a fifth)."""

    def first_step(used: tuple[int, int] | None) -> float:
        q = QualityController(2880, 936, 2, 60.0, (300, 50000), 2500)
        for _ in range(10):
            for _ in range(30):
                q.frame_rendered(30.0)  # 1.8 periods a frame
                q.frame_sent(30.0)
            if used is not None:
                q.frame_used(*used)
            q.decide(1.0)
            if q.state.scale < 1.0:
                return q.state.scale
        raise AssertionError("no step down")

    from_budget, from_frame = first_step(None), first_step((1160, 888))
    used = math.sqrt(1160 * 888 / (2880 * 936))
    assert from_frame < 0.8 * used and from_frame < 0.75 * from_budget, (from_budget, from_frame, used)
