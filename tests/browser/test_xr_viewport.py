"""The web client's content boxes and depth reprojection in a live session (issue 28): `vvcast serve` sends each
eye's box (and, asked, its depth grid) and the XR path under iwer draws the figure where the whole-eye stream draws
it, in both eyes, with nothing refused; frames whose boxes or depth grids cannot be used are refused by the XR and the
desktop page alike, counted and logged, and drawing goes on once good ones come again."""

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


#: wraps the page's frame-message handler so that each message is spoiled in one of the ways a client must refuse
#: (the server's own messages are good: this is the bad input the client must stand), in turn
SPOIL_JS = """(kinds) => {
  const app = window.vvcast.app;
  app._goodFrameMeta = app._goodFrameMeta ?? app.onFrameMeta;
  let k = 0;
  const spoil = {
    box: (m) => { if (m.viewport?.length) m.viewport[0].box = [0, 0, 100000, 10]; },
    grids: (m) => { if (m.depth) m.depth.eyes = m.depth.eyes.slice(0, 1); },
    size: (m) => { if (m.depth) m.depth.rows += 1; },
    packed: (m) => { m.foveation = { views: 2, eye: [8, 8], centre: [4, 4], packed: [6, 6] }; },
  };
  app.onFrameMeta = (msg) => { spoil[kinds[k++ % kinds.length]](msg); app._goodFrameMeta(msg); };
}"""
HEAL_JS = "() => { const app = window.vvcast.app; app.onFrameMeta = app._goodFrameMeta; }"


def _refusals(log: PageLog) -> list[str]:
    return [line for line in log.lines if line.startswith("console.warning: vvcast: frame") and "refused" in line]


def test_bad_boxes_and_depth_grids_are_refused_counted_and_logged(still_server, browser_ctx) -> None:  # noqa: F811
    page = browser_ctx.new_page()
    log = PageLog(page)
    page.goto(still_server.url + "/?xr_emulator=metaQuest3&stats=1&eye_h=480&fps=72&adapt=0&viewport=1")
    s = wait_stats(page, "s.connected && window.vvcast.ready && s.framesShown > 0", 60, log, "desktop session")
    # the desktop page: a box outside the view is refused, not drawn
    page.evaluate(SPOIL_JS, ["box"])
    wait_stats(page, f"s.framesRefused >= {s['framesRefused'] + 3}", 60, log, "desktop refusals")
    assert "is outside the 640x480 eye" in stats(page)["lastRefusal"], stats(page)["lastRefusal"]
    page.evaluate(HEAL_JS)
    page.evaluate("() => window.vvcast.setReprojection('depth')")  # a new session, with depth grids
    _set_head(page, [0, 1.6, 0], [0, 0, 0, 1])
    page.click("#enter-vr")
    s = wait_stats(page, "s.mode === 'immersive-vr' && s.connected && s.viewport", 60, log, "XR session")
    s = wait_stats(page, f"s.framesShown >= {s['framesShown'] + 3}", 60, log, "XR frames")
    for kind, phrase in (
        ("box", "is outside the"),
        ("grids", "depth.eyes must list one grid for each of the 2 eyes"),
        ("size", "not 33x32 uint16"),
        ("packed", "content boxes are never packed"),
    ):
        before = stats(page)["framesRefused"]
        page.evaluate(SPOIL_JS, [kind])
        wait_stats(page, f"s.framesRefused >= {before + 2} && s.lastRefusal.includes({phrase!r})", 60, log, kind)
        page.evaluate(HEAL_JS)
        assert any(phrase in line for line in _refusals(log)), (phrase, _refusals(log)[-4:])
    assert all("\n" not in line for line in _refusals(log))
    s = stats(page)
    wait_stats(page, f"s.framesShown >= {s['framesShown'] + 5}", 60, log, "frames drawn again")
    r = _read_back(page)
    assert r["meshEyes"] == 2 and sorted(r["placement"]) == ["0", "1"], r
    page.evaluate("() => window.vvcast.exitXR()")
    assert not [line for line in log.lines if line.startswith("pageerror")], str(log)
    page.close()
