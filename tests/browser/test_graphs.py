"""Issue 19's live graphs in the real browser: the stats overlay's rolling plots draw and move as frames arrive, and
under WebXR emulation (iwer) the HUD appears in the XR framebuffer when a controller button (or the overlay) turns
it on, is absent when off, and changes nothing the stream measures."""

from __future__ import annotations

import base64
import io
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from .harness import PageLog, stats, wait_stats

pytestmark = [pytest.mark.browser, pytest.mark.slow]

#: a directory to save the docs' screenshots into (docs/img: client-graphs.png, xr-hud.png), set to refresh them
SCREENSHOT_DIR = os.environ.get("VVCAST_SCREENSHOT_DIR")
TRACE = Path(__file__).resolve().parents[3] / "shared" / "traces" / "hololens" / "2.csv"

#: each time plot's line colour (client_web/js/plots.js COLOURS) that must be drawn in its plotting area
LINE_COLOURS = {
    "m2p": (0x5B, 0x8D, 0xEF),  # the pose -> encoder stage
    "lookahead": (0x6C, 0xC3, 0x6C),
    "angle": (0xFF, 0x6B, 0x6B),
    "position": (0xFF, 0x9E, 0xC4),
    "fps": (0xF2, 0xF2, 0xF2),
    "bitrate": (0x7F, 0xD4, 0xFF),  # sent, the server's
}


def _save_small_png(png: bytes, name: str, scale: float = 1.0) -> None:
    """Save a screenshot for the docs under SCREENSHOT_DIR, scaled, in 256 colours if it must (< 200 KB)."""
    if not SCREENSHOT_DIR:
        return
    img = Image.open(io.BytesIO(png)).convert("RGB")
    if scale != 1.0:
        img = img.resize((round(img.width * scale), round(img.height * scale)), Image.LANCZOS)
    out = Path(SCREENSHOT_DIR) / name
    out.parent.mkdir(parents=True, exist_ok=True)
    img.save(out, optimize=True)
    if out.stat().st_size > 190_000:
        img.quantize(256, method=Image.Quantize.FASTOCTREE).save(out, optimize=True)
    assert out.stat().st_size < 200_000, f"{out} is {out.stat().st_size} bytes"


def _plot_areas(page) -> dict:
    """Each plot's plotting area on the overlay canvas (CSS px), from the page's own layout function."""
    return page.evaluate(
        """async () => { const m = await import('/js/plots.js'); const r = document.getElementById('s-graphs')
           .getBoundingClientRect(); const l = m.graphLayout({x: 0, y: 0, w: r.width, h: r.height}, {font: 10});
           return Object.fromEntries(Object.entries(l).map(([k, v]) => [k, v.area])); }"""
    )


def _line_pixels(img: np.ndarray, area: dict, colour: tuple[int, int, int]) -> np.ndarray:
    y0, y1 = int(area["y"]) + 1, int(area["y"] + area["h"]) - 1
    x0, x1 = int(area["x"]) + 1, int(area["x"] + area["w"]) - 1
    crop = img[y0:y1, x0:x1].astype(int)
    return np.abs(crop - np.array(colour)).max(axis=2) <= 24


def _graphs_png(page) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(page.locator("#s-graphs").screenshot())).convert("RGB"))


def test_overlay_plots_draw_and_move(vv_server, browser_ctx):
    page = browser_ctx.new_page()
    log = PageLog(page)
    page.goto(vv_server.url + "/?stats=1")
    wait_stats(page, "s.connected && window.vvcast.ready", 60, log, "connected")
    assert TRACE.is_file(), f"{TRACE}: the real head motion every plot needs is missing (../shared)"
    page.evaluate("([text]) => window.vvcast.loadTrace(text, '2.csv')", [TRACE.read_text()])
    wait_stats(
        page,
        "s.framesShown >= 90 && window.vvcast.graphs.series.stages.points.length >= 30 && "
        # the look-ahead follows the measured M2P, so its line runs close to (and partly under) the M2P one: 3 s of
        # it, so that enough of it shows
        "window.vvcast.graphs.series.lookahead.points.length >= 90 && "
        "window.vvcast.graphs.series.regDeg.points.length >= 60 && "
        "window.vvcast.graphs.series.serverBitrate.points.length >= 4",  # 3 s of line: well over 40 px
        90,
        log,
        "90 frames shown and plotted",
    )
    areas = _plot_areas(page)
    assert set(areas) >= set(LINE_COLOURS) | {"settings"}, areas
    first = _graphs_png(page)
    page.wait_for_timeout(1500)
    second = _graphs_png(page)
    assert first.shape[0] > 300 and first.shape[1] > 300, first.shape
    for plot, colour in LINE_COLOURS.items():
        a, b = _line_pixels(first, areas[plot], colour), _line_pixels(second, areas[plot], colour)
        # > 15 px: a series near zero (the registration error on an idle box is a few tenths of a degree) runs
        # along its plot's axis, which hides part of it
        assert a.sum() > 15 and b.sum() > 15, f"{plot}: its line is not drawn ({a.sum()}, {b.sum()} px)"
        moved = (a != b).sum()
        assert moved > 20, f"{plot}: the plot did not move in 1.5 s ({moved} px changed)"
    series = page.evaluate("() => window.vvcast.graphs.series.m2p.points.slice(-5).map((p) => p[1])")
    assert all(5 < v < 1000 for v in series), series
    # the settings line names the stream the server chose: its quality controller's size when it reports one
    # (issue 15: a loaded box scales the stream down), else welcome's
    size = page.evaluate(
        """() => { const a = window.vvcast.app; const q = a.stats.server && a.stats.server.quality;
           const w = q || a.connection.welcome; return [[a.graphs.settings.width, a.graphs.settings.height],
           [w.width, w.height], Boolean(q), a.graphs.qualityReported]; }"""
    )
    assert size[0] == size[1] and size[2] == size[3], size
    _save_small_png(page.screenshot(clip={"x": 0, "y": 0, "width": 900, "height": 720}), "client-graphs.png")
    assert not [line for line in log.lines if line.startswith("pageerror")], str(log)


def _press(page, button: str) -> None:
    """Press and release a button of the emulated right controller, a few XR frames apart."""
    page.evaluate(f"() => window.vvcast.xrDevice.controllers.right.updateButtonValue({button!r}, 1)")
    frames = page.evaluate("() => window.vvcast.xr.xrFrames")
    page.wait_for_function(f"() => window.vvcast.xr.xrFrames >= {frames + 3}", timeout=20_000)
    page.evaluate(f"() => window.vvcast.xrDevice.controllers.right.updateButtonValue({button!r}, 0)")
    frames = page.evaluate("() => window.vvcast.xr.xrFrames")
    page.wait_for_function(f"() => window.vvcast.xr.xrFrames >= {frames + 3}", timeout=20_000)


def test_xr_hud_toggled_by_the_controller(vv_server, browser_ctx):
    page = browser_ctx.new_page()
    log = PageLog(page)
    page.goto(vv_server.url + "/?xr_emulator=metaQuest3")
    wait_stats(page, "s.connected && window.vvcast.ready", 60, log, "desktop session before XR")
    page.evaluate(
        "() => { const d = window.vvcast.xrDevice; d.position.set(0, 1.6, 0); d.quaternion.set(0, 0, 0, 1); }"
    )
    desktop = stats(page)["session"]
    page.click("#enter-vr")
    s = wait_stats(
        page,
        f"s.mode === 'immersive-vr' && s.connected && s.session !== {desktop!r} && s.framesShown > 10",
        60,
        log,
        "immersive-vr streaming",
    )
    assert s["hud"] is False, "the HUD is off by default"
    off = page.evaluate("() => window.vvcast.hudReadBack()")
    assert off["enabled"] is False and off["pixels"] > 2000, off
    assert off["backgroundFraction"] < 0.02, f"HUD-coloured pixels with the HUD off: {off}"

    _press(page, "b-button")  # B on the right controller (xr-standard button 5)
    s = wait_stats(page, "s.hud === true", 10, log, "the controller's B button turned the HUD on")
    shown_on, errors_on = s["framesShown"], s["errors"]
    page.wait_for_timeout(600)
    on = page.evaluate("() => window.vvcast.hudReadBack()")
    assert on["enabled"] is True and on["rect"] == off["rect"], (on, off)
    assert on["backgroundFraction"] > 0.3, f"the HUD panel is not in the XR framebuffer: {on}"
    page.wait_for_timeout(1500)
    later = page.evaluate("() => window.vvcast.hudReadBack()")
    assert later["checksum"] != on["checksum"], "the HUD's plots did not move"
    # both eyes: the panel is in the right eye too (the whole layer read back by the video renderer's read-back)
    eyes = page.evaluate("() => window.vvcast.xrReadBack()")["eyes"]
    assert len(eyes) == 2 and all(e["litPixels"] > 0 for e in eyes)
    # the stream goes on measuring as before: shown frames reported, one pose per XR frame
    before = page.evaluate("() => [window.vvcast.xr.xrFrames, window.vvcast.stats.posesSent]")
    s = wait_stats(page, f"s.framesShown >= {shown_on + 20}", 60, log, "frames shown with the HUD on")
    after = page.evaluate("() => [window.vvcast.xr.xrFrames, window.vvcast.stats.posesSent]")
    assert abs((after[1] - before[1]) - (after[0] - before[0])) <= 2, (before, after)
    assert s["hud"] is True and s["errors"] == errors_on, s  # (entering XR may leave one: the last session's tag)
    _save_small_png(page.screenshot(clip={"x": 0, "y": 0, "width": 640, "height": 720}), "xr-hud.png")  # left eye
    if SCREENSHOT_DIR:  # and the panel itself, at the resolution it is drawn in (a headset shows it that sharp)
        url = page.evaluate("() => window.vvcast.hud.canvas.toDataURL('image/png')")
        _save_small_png(base64.b64decode(url.split(",", 1)[1]), "xr-hud-panel.png", scale=0.75)

    # the overlay's switch (window.vvcast.setHud, as its checkbox calls it) turns it off again
    page.evaluate("() => window.vvcast.setHud(false)")
    gone = page.evaluate("() => window.vvcast.hudReadBack()")
    assert gone["enabled"] is False and gone["backgroundFraction"] < 0.02, gone
    page.evaluate("() => window.vvcast.exitXR()")
    wait_stats(page, "s.mode === 'desktop'", 20, log, "back to desktop")
    assert not [line for line in log.lines if line.startswith("pageerror")], str(log)
