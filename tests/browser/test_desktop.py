"""Desktop mode end to end: real `vvcast serve`, real Chromium, real WebRTC video with in-band frame tags."""

from __future__ import annotations

import io
import os
import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from timed_bounds import record_bound

from .harness import PageLog, stats, wait_stats

pytestmark = [pytest.mark.browser, pytest.mark.slow]

#: where to save the screenshot for docs/img/desktop-client.png (set by whoever refreshes the docs)
SCREENSHOT_OUT = os.environ.get("VVCAST_SCREENSHOT_OUT")


def _metric(text: str, name: str, **labels: str) -> float:
    lab = ",".join(f'{k}="{v}"' for k, v in labels.items())
    pat = re.escape(name) + (r"\{" + re.escape(lab) + r"\}" if lab else "") + r" ([0-9.e+-]+)"
    m = re.search("^" + pat + "$", text, re.M)
    assert m, f"{name}{{{lab}}} is not in /metrics"
    return float(m.group(1))


def test_desktop_end_to_end(vv_server, browser_ctx, tmp_path, request):
    page = browser_ctx.new_page()
    log = PageLog(page)
    page.goto(vv_server.url + "/?stats=1&adapt=0")  # the picture at the asked size (the controller has its tests)
    s = wait_stats(page, "s.framesShown >= 100", 90, log, "100 frames shown with decoded tags")

    # every shown frame's tag decoded, numbers strictly increasing within the session
    shown = page.evaluate("() => window.vvcast.shownLog.map((x) => [x.frame, x.tMs, x.session])")
    session = s["session"]
    frames = [f for f, _, sess in shown if sess == session]
    assert len(frames) >= 100
    assert all(b > a for a, b in zip(frames, frames[1:], strict=False)), f"out of order: {frames[:200]}"
    times = [t for _, t, sess in shown if sess == session]
    assert all(b >= a for a, b in zip(times, times[1:], strict=False)), "display times go backwards"
    assert s["framesOutOfOrder"] == 0
    # most presented frames carry a readable tag (see the final report: ~10% arrive with one stale 8x8 block)
    assert s["framesShown"] >= 0.6 * s["videoCallbacks"], s

    # the `shown` reports reached the server: its own M2P measurement and /metrics count them
    s = wait_stats(page, "s.server && s.server.m2p_ms && s.server.m2p_ms.n >= 50", 30, log, "server M2P")
    metrics = vv_server.get("/metrics")
    assert _metric(metrics, "vvcast_messages_total", type="shown") >= 50
    assert _metric(metrics, "vvcast_m2p_seconds_count") >= 50
    # the poses go on the unordered data channel once it is open (docs/protocol.md), and the server takes them
    assert _metric(metrics, "vvcast_poses_received_total", via="datachannel") >= 50
    assert s["posesVia"]["datachannel"] >= 50 and s["posesVia"]["datachannel"] > 10 * s["posesVia"]["websocket"], s
    assert s["server"]["poses"]["datachannel"] >= 50 and s["server"]["poses"]["channel_open"] is True, s["server"]

    # the look-ahead follows the measured M2P (default: no fixed --lat-ms), and the page's own M2P agrees;
    # medians over a few seconds of the server's stats, as a loaded box makes single seconds jumpy
    samples = []
    for _ in range(5):
        page.wait_for_timeout(1000)
        s = stats(page)
        samples.append((s["server"]["m2p_ms"]["p50"], s["server"]["lookahead_ms"], s["m2pLocalMs"]))
    m2p = float(np.median([x[0] for x in samples]))
    look_err = float(np.median([abs(x[1] - x[0]) for x in samples]))
    record_bound(request.node.nodeid, "m2p_p50_ms_lower", m2p, 5.0, "min")
    record_bound(request.node.nodeid, "m2p_p50_ms_upper", m2p, 400.0, "max")
    record_bound(request.node.nodeid, "lookahead_off_m2p_ms", look_err, max(15.0, 0.35 * m2p), "max")
    assert 5 < m2p < 400, samples
    assert look_err < max(15.0, 0.35 * m2p), f"look-ahead does not follow M2P: (m2p, look, local) {samples}"
    # the page's own M2P against the server's: means of the samples, not medians: each side's value is itself a
    # window median, and M2P is bimodal on a loaded box (a frame makes one display refresh or the next), so each
    # flips between the two modes as its window moves (seen: 49 / 82 ms on both sides, out of phase) and a median
    # of five such samples picks either mode
    local = [x[2] for x in samples if x[2] is not None]
    server_mean = float(np.mean([x[0] for x in samples]))
    local_off_ms = abs(float(np.mean(local)) - server_mean) if local else None
    record_bound(request.node.nodeid, "page_m2p_off_server_ms", local_off_ms, max(30.0, 0.5 * server_mean), "max")
    assert local and abs(float(np.mean(local)) - server_mean) < max(30.0, 0.5 * server_mean), samples
    assert s["connected"] is True and s["connectionState"] == "connected"
    # 40 % of the server's 30 fps: headless Chromium shows 27-29 a second of a 30 fps stream (../shared/recipes/
    # README.md), so half the rate left a fresh box under 2x margin; a stalled or 2.5x slower stream still fails
    record_bound(request.node.nodeid, "fps", s["fps"], 12.0, "min")
    assert s["fps"] >= 12 and s["bitrateKbps"] and s["bitrateKbps"] > 0, s
    assert s["registrationErrorDeg"] is not None and s["predictor"] in s["predictors"], s

    # a screenshot shows the figure: lit, coloured pixels around the centre of the window
    png = page.screenshot()
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    h, w, _ = img.shape
    centre = img[h // 4 : 3 * h // 4, w // 3 : 2 * w // 3]
    lit = centre.sum(axis=2) > 90
    assert lit.mean() > 0.05, f"only {lit.mean():.3f} of the centre is lit: no figure?"
    chroma = centre.max(axis=2) - centre.min(axis=2)
    assert (chroma[lit] > 40).mean() > 0.2, "the lit pixels are grey: not the figure's texture colours"
    (tmp_path / "desktop.png").write_bytes(png)
    if SCREENSHOT_OUT:
        Path(SCREENSHOT_OUT).write_bytes(png)
    assert not [line for line in log.lines if line.startswith("pageerror")], str(log)


def test_desktop_controls_and_predictor_switch(vv_server, browser_ctx):
    page = browser_ctx.new_page()
    log = PageLog(page)
    page.goto(vv_server.url + "/?stats=1&adapt=0")  # the picture at the asked size (the controller has its tests)
    s = wait_stats(page, "s.connected && s.predictors.length > 1 && s.posesSent > 10", 60, log, "connected")
    assert s["pose"]["position"] == pytest.approx([0, 1.6, 0]), "the head stands at the demo's eye height"
    # headless Chromium has no XR hardware: no Enter VR/AR buttons
    assert page.evaluate("() => window.vvcast.ready") is True
    assert not page.is_visible("#enter-vr") and not page.is_visible("#enter-ar")
    assert s["pose"]["orientation"] == pytest.approx([0, 0, 0, 1])

    # drag right: turn right (negative yaw about +y in WebXR)
    page.mouse.move(640, 360)
    page.mouse.down()
    page.mouse.move(740, 360, steps=5)
    page.mouse.up()
    q = stats(page)["pose"]["orientation"]
    yaw_deg = np.degrees(2 * np.arctan2(q[1], q[3]))
    assert yaw_deg == pytest.approx(-25.0, abs=1.0), q
    # W walks forward along the view direction (yawed -25 deg: towards -z and +x)
    page.keyboard.down("w")
    page.wait_for_timeout(500)
    page.keyboard.up("w")
    p = stats(page)["pose"]["position"]
    assert p[2] < -0.2 and p[0] > 0.05 and p[1] == pytest.approx(1.6), p

    # the predictor menu in the overlay switches it live (set_predictor; the server's next stats confirm)
    other = next(name for name in s["predictors"] if name != s["predictor"])
    page.select_option("#s-predictor", other)
    wait_stats(page, f"s.predictor === {other!r}", 10, log, f"predictor switched to {other}")
    assert stats(page)["lastError"] is None, stats(page)

    # a bad trace file is refused with the line and the reason, and the page keeps running
    page.set_input_files(
        "#trace-file", files=[{"name": "bad.csv", "mimeType": "text/csv", "buffer": b"timestamp,x\n1,2\n"}]
    )
    s = wait_stats(page, "s.lastError !== null", 5, log, "bad trace refused")
    assert s["lastError"].startswith("bad_trace: bad.csv: line 1: expected the header"), s["lastError"]
    assert "bad.csv: line 1" in page.inner_text("#status")

    # a good trace plays at its timing; Esc hands the head back to the mouse and keys where the trace ended
    t0 = 637231069485244909  # 6 poses 10 ms apart, turning 4 deg each about Unity's +y
    rows = [
        f"{t0 + i * 100_000}, 0, 0.1, {0.05 * i}, 0, {np.sin(np.radians(2 * i))}, 0, {np.cos(np.radians(2 * i))}"
        for i in range(6)
    ]
    csv = "timestamp,x,y,z,qx,qy,qz,qw\n" + "\n".join(rows) + "\n"
    page.set_input_files("#trace-file", files=[{"name": "turn.csv", "mimeType": "text/csv", "buffer": csv.encode()}])
    s = wait_stats(page, "s.trace !== null && s.trace.done", 5, log, "short trace played")
    assert s["trace"]["poses"] == 6 and s["trace"]["durationMs"] == pytest.approx(50.0)
    end_pose = s["pose"]
    page.keyboard.press("Escape")
    s = wait_stats(page, "s.trace === null", 5, log, "trace stopped")
    page.wait_for_timeout(200)
    s = stats(page)
    assert s["pose"]["position"] == pytest.approx(end_pose["position"], abs=1e-9)
    assert s["pose"]["orientation"] == pytest.approx(end_pose["orientation"], abs=1e-6)


def _negotiated_codec(page) -> str | None:
    """The video codec the peer connection negotiated (the sound's Opus is a codec entry of its own)."""
    return page.evaluate(
        """async () => { const r = await window.vvcast.connection.pc.getStats(); let c = null;
           r.forEach((s) => { if (s.type === "codec" && s.mimeType.startsWith("video/")) c = s.mimeType; });
           return c; }"""
    )


@pytest.mark.parametrize("codec,mime", [("vp8", "video/VP8"), ("h264", "video/H264")])
def test_codec_from_the_url_is_negotiated(vv_server, browser_ctx, codec, mime):
    page = browser_ctx.new_page()
    log = PageLog(page)
    page.goto(vv_server.url + f"/?codec={codec}")
    s = wait_stats(page, "s.connected && s.framesShown >= 30", 60, log, f"{codec} frames shown")
    assert page.evaluate("() => window.vvcast.connection.welcome.codec") == codec
    assert _negotiated_codec(page) == mime
    frames = [x["frame"] for x in page.evaluate("() => window.vvcast.shownLog") if x["session"] == s["session"]]
    assert all(b > a for a, b in zip(frames, frames[1:], strict=False)), frames
