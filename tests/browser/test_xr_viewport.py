"""The web client's content boxes and depth reprojection in a live session (issue 28): `vvcast serve` sends each
eye's box (and, asked, its depth grid) and the XR path under iwer draws the figure where the whole-eye stream draws
it, in both eyes, with nothing refused."""

from __future__ import annotations

import pytest

from .harness import PageLog, stats, wait_stats
from .test_xr import _read_back, _set_head, _still_eyes, still_server  # noqa: F401 (still_server: the fixture)

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def _still_depth_eyes(browser_ctx, url: str) -> tuple[dict, dict]:
    """As _still_eyes with ?reprojection=depth, waiting for fewer frames: a depth session streams slowly on a
    loaded box (the server reads back each frame's depth)."""
    page = browser_ctx.new_page()
    log = PageLog(page)
    page.goto(url)
    wait_stats(page, "s.connected && window.vvcast.ready", 60, log, "desktop session (depth)")
    _set_head(page, [0, 1.6, 0], [0, 0, 0, 1])
    page.click("#enter-vr")
    s = wait_stats(page, "s.mode === 'immersive-vr' && s.connected && s.framesShown > 0", 60, log, "depth session")
    wait_stats(page, f"s.framesShown >= {s['framesShown'] + 3}", 120, log, "3 frames drawn (depth)")
    r = _read_back(page)
    s = stats(page)
    page.evaluate("() => window.vvcast.exitXR()")
    assert not [line for line in log.lines if line.startswith("pageerror")], str(log)
    page.close()
    return r, s


def test_webxr_content_boxes_draw_the_figure_where_whole_eyes_do(still_server, browser_ctx) -> None:  # noqa: F811
    base = still_server.url + "/?xr_emulator=metaQuest3&stats=1&eye_h=480&fps=72&adapt=0"
    whole, s_whole = _still_eyes(browser_ctx, base + "&viewport=0", "whole eyes")
    boxed, s_boxed = _still_eyes(browser_ctx, base + "&viewport=1", "content boxes")
    deep, s_deep = _still_depth_eyes(browser_ctx, base + "&viewport=1&reprojection=depth")
    assert whole["placement"] is None and s_whole["viewport"] is False
    assert s_boxed["framesRefused"] == 0, s_boxed["lastRefusal"]
    # the desktop session's frames (one eye, one depth grid) are never drawn in the headset after entering XR: the
    # <video> shows them, frozen, until the XR session's track comes (they were once refused for their one grid)
    assert s_deep["framesRefused"] == 0, s_deep["lastRefusal"]
    for r, s in ((boxed, s_boxed), (deep, s_deep)):
        assert s["viewport"] is True
        assert sorted(r["placement"]) == ["0", "1"], r["placement"]  # both eyes have a box
        for placed in r["placement"].values():
            assert placed["box"][2] * placed["box"][3] < 0.8 * placed["eyeW"] * placed["eyeH"], placed  # not the eye
    assert deep["method"] == "depth" and s_deep["reprojectionMethod"] == "depth"
    assert deep["meshEyes"] == 2, deep  # the grids are decoded in the XR frame that draws them: no rotation meanwhile
    for a, b, c in zip(whole["eyes"], boxed["eyes"], deep["eyes"], strict=True):
        for what, other in (("boxes", b), ("depth", c)):
            assert (a["width"], a["height"]) == (other["width"], other["height"])
            assert other["transparentFraction"] == 0.0  # VR: opaque, the clear colour around the box
            assert other["litPixels"] == pytest.approx(a["litPixels"], rel=0.05), (what, a, other)
            assert other["centroid"] == pytest.approx(a["centroid"], abs=3.0), (what, a, other)
            assert other["meanRGB"] == pytest.approx(a["meanRGB"], abs=8), (what, a, other)
