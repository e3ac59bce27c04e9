"""The content's sound in the web client (client_web/js/audio.js): real `vvcast serve` with the demo (its soundtrack
of markers), real Chromium, the WebRTC audio track through Web Audio's HRTF panner at the figure; blocked until a
click, then the ears' meters hear the markers; turning the head 180 degrees swaps the left and right energy; mute."""

from __future__ import annotations

import pytest

from .harness import PageLog, running_server, wait_stats

pytestmark = [pytest.mark.browser, pytest.mark.slow]

#: a page function: each ear's RMS level every 10 ms for ``ms`` ms, as [[left, right], ...]
SAMPLE_LEVELS = """(ms) => new Promise((done) => {
  const out = [];
  const t0 = performance.now();
  const id = setInterval(() => {
    out.push(window.vvcast.audio.levels());
    if (performance.now() - t0 > ms) { clearInterval(id); done(out); }
  }, 10);
})"""


def _bursts(levels: list[list[float]], threshold: float) -> int:
    """How many times the louder ear's level rises over ``threshold`` (the markers, over the quiet hum)."""
    count, above = 0, False
    for left, right in levels:
        loud = max(left or 0.0, right or 0.0) > threshold
        count += loud and not above
        above = loud
    return count


def _energy(levels: list[list[float]]) -> tuple[float, float]:
    return sum((lv or 0.0) ** 2 for lv, _ in levels), sum((rv or 0.0) ** 2 for _, rv in levels)


def test_the_sound_plays_at_the_figure_and_follows_the_head(vv_server, browser_ctx):
    page = browser_ctx.new_page()
    log = PageLog(page)
    page.goto(vv_server.url + "/?stats=1")
    wait_stats(page, "s.framesShown >= 30 && s.sound !== 'none' && s.sound !== 'waiting'", 90, log, "frames, track")
    welcome = page.evaluate("() => window.vvcast.connection.welcome.audio")
    assert welcome["codec"] == "opus" and len(welcome["position_m"]) == 3, welcome
    # autoplay: nothing plays before a gesture, and the page says so
    assert page.evaluate("() => window.vvcast.audio.state") == "blocked"
    assert "click" in page.locator("#s-sound").inner_text()
    page.mouse.click(640, 360)  # the first click starts it
    wait_stats(page, "s.sound === 'playing'", 20, log, "the sound playing after a click")
    assert page.locator("#mute").is_visible() and page.locator("#volume").is_visible()

    # the markers (twice a second, docs/assets.md) over the hum, on the panner's output
    levels = page.evaluate(SAMPLE_LEVELS, 3000)
    loudest = sorted(max(lv or 0, rv or 0) for lv, rv in levels)
    hum, peak = loudest[len(loudest) // 2], loudest[-1]
    assert peak > 0.05 and peak > 2 * hum, (peak, hum, log)
    assert _bursts(levels, hum + (peak - hum) / 3) >= 3, levels[::20]  # six in 3 s; a loaded box drops some

    # the figure on one side, then on the other: turning the head 180 degrees swaps the ears' energy
    ratios = []
    for yaw in (90.0, -90.0):
        page.evaluate(f"() => {{ window.vvcast.control.yawDeg = {yaw}; }}")
        page.wait_for_timeout(300)  # the listener follows in the next animation frames
        left, right = _energy(page.evaluate(SAMPLE_LEVELS, 2000))
        ratios.append(left / max(right, 1e-12))
    assert (ratios[0] > 1.5 and ratios[1] < 1 / 1.5) or (ratios[0] < 1 / 1.5 and ratios[1] > 1.5), ratios

    # mute (the meters are before the volume: they still hear it) and back
    page.locator("#mute").click()
    assert page.evaluate("() => window.vvcast.audio.state") == "muted"
    page.wait_for_timeout(200)  # the gain glides to 0 (10 ms time constant)
    assert page.evaluate("() => window.vvcast.audio.gain.gain.value") < 0.01
    page.locator("#mute").click()
    assert page.evaluate("() => window.vvcast.audio.state") == "playing"


def test_no_sound_without_audio_in_the_session(browser_ctx, tmp_path):
    with running_server(tmp_path, extra=["--no-audio"]) as server:
        page = browser_ctx.new_page()
        log = PageLog(page)
        page.goto(server.url + "/?stats=1")
        wait_stats(page, "s.framesShown >= 10", 90, log, "frames")
        assert page.evaluate("() => window.vvcast.audio.state") == "none"
        assert page.evaluate("() => window.vvcast.connection.welcome.audio") is None
        assert not page.locator("#mute").is_visible()
