"""The quality controller (server/stream/quality.py) in the situations two of its rules were made for, each
modelled on what the live stream did on the 2-core development box, and each failing with its rule reverted
(docs/measurements.md records the reverted runs):

- a severe shortfall is acted on after two intervals and one settling interval (the timing before was 3 + 3 + 2):
  a Quest-3-class request, 7 fps at the size asked for and 35 fps at the first step down, must hold its rate
  within 6 intervals (it took 11 before);
- the bitrate target never ramps past 1.5x what was sent (+ 10 kbit/s, libwebrtc's AIMD rule): an encoder that
  undershoots its target must not let the target climb, untested, far past a link it then meets all at once."""

from __future__ import annotations

import random

import pytest

from server.stream.quality import NetworkReport, QualityController, QualityState

QUEST3_FPS = 72.0
#: frames sent at or over this share of the rate asked for hold it (the controller's own "behind" is under 93 %)
HOLDS = 0.93


def quest3() -> QualityController:
    """A Quest-3-class request: two 2064x2208 eyes at 72 Hz."""
    return QualityController(
        full_width=4128,
        full_height=2208,
        views=2,
        asked_fps=QUEST3_FPS,
        bitrate_range_kbps=(300, 30000),
        start_kbps=2500,
    )


def feed(q: QualityController, render_ms: float, encode_ms: float, fps_sent: float, net=None) -> QualityState:
    """One 1 s interval: ``fps_sent`` frames, each rendered and encoded in the times given."""
    for _ in range(max(1, round(fps_sent))):
        q.frame_rendered(render_ms)
        q.frame_sent(encode_ms)
    return q.decide(1.0, net)


@pytest.mark.parametrize(
    ("full_ms", "exponent"),
    [
        (143.0, 0.77),  # 7.0 fps at the size asked for, 35.5 at the first step down (scale 0.35)
        (125.0, 0.70),  # 8.0 and 35.0
        (160.0, 0.80),  # 6.2 and 33.8
    ],
)
def test_a_quest3_class_request_holds_its_rate_within_six_intervals(full_ms: float, exponent: float) -> None:
    """Frame times as a Quest-3-class request had them on the 2-core box: 6-8 fps at the size asked for and about
    35 fps at a third of it (the cost grows slower than the pixels: part of it is per frame), frames sent as fast
    as they render. Both shortfalls are severe (under 60 % of the rate, frames over 1.5 periods), so each is acted
    on after two intervals and the next after one settling interval: the rate is held from the 7th interval on, 6 s
    after the start (with the old 3 + 3 + 2 it was the 12th: 11 s)."""
    q = quest3()
    held_from = None
    sent_log = []
    for interval in range(1, 21):
        s = q.state
        area = (s.width * s.height) / (q.full_width * q.full_height)
        render_ms = full_ms * area**exponent
        fps = min(s.fps, 1000.0 / render_ms)
        sent_log.append((interval, round(s.scale, 3), s.fps, round(fps, 1)))
        if held_from is None and s.fps == QUEST3_FPS and fps >= HOLDS * QUEST3_FPS:
            held_from = interval
        feed(q, render_ms, 0.6 * render_ms, fps)
    assert held_from is not None and held_from <= 7, sent_log
    # and it stays at a size it holds, at the rate asked for, not run down to the floor
    assert q.state.fps == QUEST3_FPS and q.state.scale >= 0.15, (q.state, sent_log)
    assert all(fps >= HOLDS * QUEST3_FPS for i, _, _, fps in sent_log if i >= held_from), sent_log


@pytest.mark.parametrize("seed", range(5))
def test_an_undershooting_encoder_does_not_ramp_the_target_past_a_link_it_has_not_met(seed: int) -> None:
    """A HoloLens-2-class stream (two 1392x448 eyes at 60 Hz) behind a 5 Mbit/s link it has not met yet: for 15 s of
    quiet content x264 sends 55-65 % of its target (more than the application-limited half, so the target may ramp,
    but nothing it sends tests the link), then the content turns busy and it sends all of it. The target stays at
    its start or within 1.5x what was sent, so the first busy second meets the link with that and loses nothing;
    without the rule the target climbed 8 % a second to over 6 Mbit/s and the first busy second lost about 20 %."""
    rng = random.Random(seed)
    link_kbps, quiet_s = 5000.0, 15
    q = QualityController(
        full_width=2784, full_height=896, views=2, asked_fps=60.0, bitrate_range_kbps=(300, 30000), start_kbps=2000
    )
    log = []
    quiet_sent_max = 0.0
    for second in range(quiet_s + 5):
        target = q.state.bitrate_kbps
        sent = target * (rng.uniform(0.55, 0.65) if second < quiet_s else 1.0)
        loss = max(0.0, 1.0 - link_kbps / sent)
        log.append((second, target, round(sent), round(loss, 3)))
        if second < quiet_s:
            assert loss == 0.0, log  # the quiet stretch never meets the link
            quiet_sent_max = max(quiet_sent_max, sent)
        elif second == quiet_s:  # the first busy second: the encoder sends its whole target
            assert target <= max(2000, 1.5 * quiet_sent_max + 10.0) and loss < 0.05, log
        net = NetworkReport(remb_kbps=sent * (1.0 - loss), sent_kbps=sent, loss_fraction=loss, rtt_ms=2.0)
        feed(q, 5.0, 2.0, 60, net)
    # once the content uses it, the target ramps again (the rule holds back only a target that is not used)
    assert log[-1][1] > 1.2 * log[quiet_s][1], log
