"""WebXR mode under an emulated XR device in the page (iwer, client_web/node_modules): headless Chromium has no
XR hardware. Real `vvcast serve`, real WebRTC; the page draws the stereo video into the XR layer with WebGL."""

from __future__ import annotations

import math

import numpy as np
import pytest

import assets

from .harness import PageLog, running_server, stats, wait_stats

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def _yaw_quat(deg: float) -> list[float]:
    h = math.radians(deg) / 2
    return [0.0, math.sin(h), 0.0, math.cos(h)]


def _set_head(page, position, orientation) -> None:
    page.evaluate(
        "([p, q]) => { const d = window.vvcast.xrDevice; d.position.set(...p); d.quaternion.set(...q); }",
        [position, orientation],
    )


def _read_back(page) -> dict:
    return page.evaluate("() => window.vvcast.xrReadBack()")


def test_webxr_vr_and_ar_under_iwer(vv_server, browser_ctx, tmp_path):
    page = browser_ctx.new_page()
    log = PageLog(page)
    # eye_h=480 (the former fixed eye height, as the default full viewport would be too heavy for the CI box),
    # fps=80 (one of the emulated Quest 3's rates, not its default: the client must switch with
    # updateTargetFrameRate), adapt=0 (the stream keeps the size asked for, which this test compares)
    # whole eyes (viewport=0): this session checks the foveated frames, which content boxes go without
    # prefer=resolution: the hello says so and the server's controller takes it (adapt=0 keeps it from acting)
    page.goto(vv_server.url + "/?xr_emulator=metaQuest3&stats=1&eye_h=480&fps=80&adapt=0&viewport=0&prefer=resolution")
    wait_stats(page, "s.connected && window.vvcast.ready", 60, log, "desktop session before XR")
    assert page.is_visible("#enter-vr") and page.is_visible("#enter-ar"), "the emulated Quest 3 offers VR and AR"
    desktop_session = stats(page)["session"]
    _set_head(page, [0, 1.6, 0], [0, 0, 0, 1])

    page.click("#enter-vr")  # a real click: Chromium wants user activation
    s = wait_stats(
        page,
        f"s.mode === 'immersive-vr' && s.connected && s.session !== {desktop_session!r} && s.framesShown > 0",
        60,
        log,
        "immersive-vr session streaming",
    )
    assert s["blendMode"] == "opaque"
    shown0 = s["framesShown"]
    s = wait_stats(page, f"s.framesShown >= {shown0 + 30}", 60, log, "30 frames drawn in XR")

    # the hello carried both eye views; the server sends one side-by-side frame of that size
    hello = page.evaluate("() => window.vvcast.app.buildHello()")
    assert hello["convention"] == "webxr" and len(hello["views"]) == 2
    left, right = hello["views"]
    assert len(left["projection"]) == 16
    ipd = right["eye_offset_m"][0] - left["eye_offset_m"][0]
    assert ipd == pytest.approx(0.063, abs=1e-4) and left["eye_offset_m"][1:] == pytest.approx([0, 0])
    # foveated encoding asked for by default (docs/foveation.md): the video is the packed frame of those eyes
    assert hello["foveation"] is True
    layout = page.evaluate("() => Array.from(window.vvcast.app.metaStore.map.values()).pop().foveation")
    assert layout["views"] == 2 and layout["eye"] == [hello["width"] // 2, hello["height"]], (layout, hello)
    video = page.evaluate("() => [vvcast.app.video.videoWidth, vvcast.app.video.videoHeight]")
    assert video == [2 * layout["packed"][0], layout["packed"][1]], (video, layout)
    info = page.evaluate("() => window.vvcast.app.xrStartInfo")
    eye_w = max(256, 2 * math.floor(480 * info["viewportWidth"] / info["viewportHeight"] / 2 + 0.5))
    assert (hello["width"], hello["height"]) == (2 * eye_w, 480), (hello["width"], hello["height"], info)
    # issue 15: the client switched the display to the rate asked for and asks the server for it, without adaptation
    assert info["frameRate"] == 80 and hello["fps"] == 80 and hello["adapt"] is False, (info, hello)
    assert page.evaluate("() => window.vvcast.app.xr.session.frameRate") == 80
    assert stats(page)["server"]["quality"]["fps"] == 80
    assert hello["prefer"] == "resolution" and stats(page)["server"]["quality"]["prefer"] == "resolution"
    # without ?fps= the highest rate offered is picked (up to 120 Hz); without ?eye_h= the viewport's full height
    picked = page.evaluate(
        "async () => (await import('/js/xr_session.js')).pickFrameRate(new Float32Array([72, 80, 90, 120, 144]), null)"
    )
    assert picked == 120

    # poses flow: the XR viewer pose, in the declared (WebXR) convention
    _set_head(page, [0.1, 1.5, -0.2], _yaw_quat(5))
    sent = stats(page)["posesSent"]
    s = wait_stats(page, f"s.posesSent > {sent + 20}", 10, log, "poses from XR frames")
    assert s["pose"]["position"] == pytest.approx([0.1, 1.5, -0.2], abs=1e-6)
    assert s["pose"]["orientation"] == pytest.approx(_yaw_quat(5), abs=1e-6)
    # one pose per XR frame, over 10 XR frames (however fast the loaded box runs the emulated device: it has been
    # seen at 4 frames/s with the server rendering on the same two cores)
    before = page.evaluate("() => [window.vvcast.xr.xrFrames, window.vvcast.stats.posesSent]")
    wait_stats(page, f"window.vvcast.xr.xrFrames >= {before[0] + 10}", 30, log, "10 more XR frames")
    after = page.evaluate("() => [window.vvcast.xr.xrFrames, window.vvcast.stats.posesSent]")
    frames_n, poses_n = after[0] - before[0], after[1] - before[1]  # frames_n >= 10: the wait above saw to it
    assert abs(poses_n - frames_n) <= 2, (frames_n, poses_n)

    # both eyes drawn: the figure in each half of the XR layer, opaque black around it
    _set_head(page, [0, 1.6, 0], [0, 0, 0, 1])
    page.wait_for_timeout(1500)  # the server's frames catch up with the still head
    r = _read_back(page)
    page.screenshot(path=str(tmp_path / "vr.png"))
    eyes = r["eyes"]
    assert len(eyes) == 2
    for eye in eyes:
        frac = eye["litPixels"] / (eye["width"] * eye["height"])
        assert 0.01 < frac < 0.6, eye
        assert eye["transparentFraction"] == 0.0
        assert max(eye["meanRGB"]) - min(eye["meanRGB"]) > 20, "the figure's colours"
    # registration error estimate over the last second of drawn frames: the head has been still, so once the
    # frames rendered for it are drawn the estimate is small (on the loaded 2-core box the XR loop can draw no new
    # video frame for over a second, when the estimate has no frames to go on: null; so wait for it)
    wait_stats(
        page,
        "s.registrationErrorDeg !== null && s.registrationErrorDeg < 3.0",
        30,
        log,
        "registration error under 3 deg with the head still",
    )
    # parallax: the eyes see the figure from 63 mm apart
    assert eyes[0]["centroid"][0] != pytest.approx(eyes[1]["centroid"][0], abs=0.5)

    # late-stage reprojection: freeze the video frame, turn the head after rendering
    page.evaluate("() => window.vvcast.setFreezeVideo(true)")
    still = _read_back(page)
    assert still["reprojection"] is True
    turn_deg = 8.0
    _set_head(page, [0, 1.6, 0], _yaw_quat(turn_deg))  # +yaw about +y: the head turns left
    page.wait_for_timeout(100)
    turned = _read_back(page)
    page.evaluate("() => window.vvcast.setReprojection(false)")
    off = _read_back(page)
    page.evaluate("() => { window.vvcast.setReprojection(true); window.vvcast.setFreezeVideo(false); }")
    assert still["frame"] == turned["frame"] == off["frame"], "the video frame stayed frozen"
    p0 = left["projection"][0]  # x focal length in NDC units
    w = eyes[0]["width"]
    expected_px = p0 * math.tan(math.radians(turn_deg)) * w / 2
    moved = turned["eyes"][0]["centroid"][0] - still["eyes"][0]["centroid"][0]
    assert moved == pytest.approx(expected_px, rel=0.25), (moved, expected_px)  # the picture moves right
    assert off["eyes"][0]["centroid"][0] == pytest.approx(still["eyes"][0]["centroid"][0], abs=3), (
        "with reprojection off the quad stays where it was"
    )
    corners = np.array(turned["corners"])
    assert corners[:, 0].min() > -1 + 0.5 * p0 * math.tan(math.radians(turn_deg)), corners
    assert off["corners"] == [[-1, -1], [1, -1], [-1, 1], [1, 1]]

    # AR on a passthrough display (alpha-blend): the black background is keyed out
    page.evaluate("() => window.vvcast.exitXR()")
    wait_stats(page, "s.mode === 'desktop'", 10, log, "back to desktop")
    _set_head(page, [0, 1.6, 0], [0, 0, 0, 1])
    page.click("#enter-ar")
    s = wait_stats(page, "s.mode === 'immersive-ar' && s.connected", 60, log, "immersive-ar session")
    assert s["blendMode"] == "alpha-blend"
    shown0 = s["framesShown"]
    wait_stats(page, f"s.framesShown >= {shown0 + 15}", 60, log, "frames drawn in AR")
    page.wait_for_timeout(1000)
    ar = _read_back(page)
    page.screenshot(path=str(tmp_path / "ar.png"))
    for eye in ar["eyes"]:
        assert eye["transparentFraction"] > 0.4, eye  # the background
        assert eye["litPixels"] / (eye["width"] * eye["height"]) > 0.01, eye  # the figure stays
    page.evaluate("() => window.vvcast.exitXR()")
    assert not [line for line in log.lines if line.startswith("pageerror")], str(log)


def _still_eyes(browser_ctx, url: str, log_what: str) -> tuple[dict, dict]:
    """Enter VR at ``url``, hold the head still, and read back what each eye drew (and the stats)."""
    page = browser_ctx.new_page()
    log = PageLog(page)
    page.goto(url)
    wait_stats(page, "s.connected && window.vvcast.ready", 60, log, f"desktop session ({log_what})")
    _set_head(page, [0, 1.6, 0], [0, 0, 0, 1])
    page.click("#enter-vr")
    s = wait_stats(page, "s.mode === 'immersive-vr' && s.connected && s.framesShown > 0", 60, log, log_what)
    wait_stats(page, f"s.framesShown >= {s['framesShown'] + 20}", 60, log, f"20 frames drawn ({log_what})")
    page.wait_for_timeout(1500)
    r = _read_back(page)
    s = stats(page)
    page.evaluate("() => window.vvcast.exitXR()")
    assert not [line for line in log.lines if line.startswith("pageerror")], str(log)
    page.close()
    return r, s


@pytest.fixture(scope="module")
def still_server(tmp_path_factory):
    """A server of the demo's static figure: two pictures taken seconds apart are of the same content (the
    volumetric demo moves its arm, so where the figure is depends on when each picture was taken)."""
    with running_server(
        tmp_path_factory.mktemp("serve-still"), extra=["--asset", str(assets.static_asset_path())]
    ) as s:
        yield s


def test_webxr_foveated_frames_unpack_to_the_whole_picture(still_server, browser_ctx):
    """The same still view with foveated encoding on and off: the unpacked picture matches the whole one (the figure
    covers the same pixels in each eye, same centroid), while the video the client got was the smaller packed frame."""
    base = still_server.url + "/?xr_emulator=metaQuest3&stats=1&eye_h=480&fps=72&adapt=0&viewport=0"
    whole, s_whole = _still_eyes(browser_ctx, base + "&foveation=0", "whole frames")
    packed, s_packed = _still_eyes(browser_ctx, base, "foveated frames")
    assert s_whole["server"]["quality"]["foveated"] is False
    assert s_packed["server"]["quality"]["foveated"] is True
    enc_w, enc_h = s_packed["server"]["quality"]["encoded"]
    assert enc_w * enc_h < 0.6 * s_whole["server"]["quality"]["width"] * s_whole["server"]["quality"]["height"]
    for a, b in zip(whole["eyes"], packed["eyes"], strict=True):
        assert (a["width"], a["height"]) == (b["width"], b["height"])
        assert b["litPixels"] == pytest.approx(a["litPixels"], rel=0.03), (a, b)
        # within 2 pixels of the rendered eye (the layer's eye is 1.5x larger here): unpacked wrongly, the figure
        # would cover 1.8x the pixels (the packed centre is 2/3 of the frame, not 1/2)
        assert b["centroid"] == pytest.approx(a["centroid"], abs=3.0), (a, b)
        assert b["meanRGB"] == pytest.approx(a["meanRGB"], abs=6), (a, b)


def test_webxr_additive_display_draws_black_as_black(vv_server, browser_ctx):
    """An additive display (HoloLens 2) shows black as see-through by itself: the page draws black, opaque."""
    page = browser_ctx.new_page()
    log = PageLog(page)
    page.goto(vv_server.url + "/?xr_emulator=metaQuest3&xr_blend=additive")
    wait_stats(page, "s.connected && window.vvcast.ready", 60, log, "desktop session before XR")
    _set_head(page, [0, 1.6, 0], [0, 0, 0, 1])
    page.click("#enter-ar")
    s = wait_stats(page, "s.mode === 'immersive-ar' && s.connected && s.framesShown > 0", 60, log, "additive AR")
    assert s["blendMode"] == "additive"
    shown0 = s["framesShown"]
    wait_stats(page, f"s.framesShown >= {shown0 + 15}", 60, log, "frames drawn in additive AR")
    for eye in _read_back(page)["eyes"]:
        assert eye["transparentFraction"] == 0.0, eye
        assert eye["litPixels"] / (eye["width"] * eye["height"]) > 0.01, eye
    page.evaluate("() => window.vvcast.exitXR()")
