"""The fake headset's reconstruction of the shown picture (headset/score/reconstruct.py) is what the web client
shows: one decoded picture drawn in real Chromium by the client's XR renderer and reprojection into an iwer WebXR
session (reconstruct_xr_page.html), the XR framebuffer read back, against reconstruct_eye on the same picture and
poses: a stereo foveated frame and a mono one, rotation reprojection on, VR and passthrough AR."""

from __future__ import annotations

import base64
import math
from pathlib import Path

import flip_evaluator
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from headset.score.reconstruct import EyeView, reconstruct_eye
from server.protocol import foveation, frametag
from server.protocol.foveation import FoveationLayout, FoveationSettings

from .harness import PageLog

pytestmark = [pytest.mark.browser, pytest.mark.slow]

PAGE = Path(__file__).with_name("reconstruct_xr_page.html")
#: the client's clear colour on an opaque display
BLACK = (0.0, 0.0, 0.0, 1.0)
#: the head at the display time (WebXR: a positive yaw turns left) and the pose the frame was rendered for, off
#: from it by a yaw and a pitch as a prediction error would be
DISPLAY = Rotation.from_euler("YX", [12.0, -4.0], degrees=True)
RENDERED = DISPLAY * Rotation.from_euler("YX", [-3.5, 2.0], degrees=True)


def _scene(h: int, w: int, seed: int) -> np.ndarray:
    """A picture with what a render has: smooth shading, hard edges, fine detail, and a black background."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    rgb = np.stack([x / w, y / h, 0.5 + 0.5 * np.sin(x / 23.0 + y / 31.0)], axis=-1) * 220 + 20
    rng = np.random.default_rng(seed)
    for _ in range(12):
        cx, cy, r = rng.uniform(0, w), rng.uniform(0, h), rng.uniform(0.03, 0.12) * min(w, h)
        disc = (x - cx) ** 2 + (y - cy) ** 2 < r * r
        rgb[disc] = rng.uniform(0, 255, 3)
    stripes = (x > 0.6 * w) & (x < 0.8 * w) & (y > 0.2 * h) & (y < 0.4 * h)
    rgb[stripes] = np.where(((x + y) // 3 % 2 == 0)[stripes, None], 250.0, 10.0)
    rgb[y > 0.75 * h] = 0.0  # the background a render leaves black (keyed out on an alpha-blend display)
    return np.rint(rgb).clip(0, 255).astype(np.uint8)


def _draw_in_browser(page, picture: np.ndarray, eyes: int, layout: FoveationLayout | None, mode: str) -> dict:
    h, w = picture.shape[:2]
    rgba = np.concatenate([picture, np.full((h, w, 1), 255, np.uint8)], axis=-1)
    return page.evaluate(
        "(args) => window.drawOnce(args)",
        {
            "pictureB64": base64.b64encode(rgba.tobytes()).decode(),
            "width": w,
            "height": h,
            "eyes": eyes,
            "layout": None if layout is None else layout.to_json(),
            "mode": mode,
            "renderedXYZW": RENDERED.as_quat().tolist(),
            "displayXYZW": DISPLAY.as_quat().tolist(),
            "reproject": True,
        },
    )


def _psnr_db(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return math.inf if mse == 0 else 10 * math.log10(255.0**2 / mse)


def _compare(result: dict, picture: np.ndarray, eyes: int, layout: FoveationLayout | None, background) -> list:
    fb = np.frombuffer(base64.b64decode(result["pixelsB64"]), np.uint8)
    fb = fb.reshape(result["height"], result["width"], 4)
    out = []
    assert len(result["views"]) == eyes
    for index, view in enumerate(result["views"]):
        x, y, vw, vh = view["viewport"]
        drawn = fb[y : y + vh, x : x + vw][::-1].astype(np.float64)  # GL rows bottom-up -> row 0 at the top
        projection = np.asarray(view["projection"], np.float64).reshape(4, 4).T  # column-major -> math notation
        eye = EyeView(
            vw,
            vh,
            projection,
            tuple(RENDERED.as_quat()),
            tuple(result["current"]),
            convention="webxr",
            blend_mode=result["blendMode"],
        )
        shown = reconstruct_eye(picture, index, eyes, layout, eye, "rotation", background)
        ours_rgb = shown.rgb.astype(np.float64) * 255
        ours_alpha = shown.alpha.astype(np.float64) * 255
        valid = shown.valid
        psnr = _psnr_db(ours_rgb[valid], drawn[valid][:, :3])
        # the layer's alpha: opaque, the client draws and clears opaque (ShownEye.alpha says what the quad covers)
        alpha_err = np.abs((255.0 if result["blendMode"] == "opaque" else ours_alpha) - drawn[..., 3])
        fov_y_deg = 2 * math.degrees(math.atan(1 / projection[1, 1]))
        _, flip_mean, _ = flip_evaluator.evaluate(
            drawn[..., :3] / 255,
            np.clip(ours_rgb / 255, 0, 1),
            "LDR",
            applyMagma=False,
            parameters={"ppd": vh / fov_y_deg},
        )
        covered = shown.alpha > 0
        out.append(
            {
                "eye": index,
                "size": (vw, vh),
                "psnr_db": psnr,
                "flip_mean": float(flip_mean),
                "alpha_err_max": float(alpha_err.max()),
                "alpha_err_mean": float(alpha_err.mean()),
                "uncovered_share": float(1 - covered.mean()),
                "off_by_more_than_8": int((np.abs(ours_rgb[valid] - drawn[valid][:, :3]).max(axis=1) > 8).sum()),
            }
        )
    return out


@pytest.fixture
def xr_page(vv_server, browser_ctx):
    """A page at the server's origin (the client's modules and iwer come from `vvcast serve`) that draws once."""

    def open_page(stereo: bool):
        page = browser_ctx.new_page()
        log = PageLog(page)
        url = f"{vv_server.url}/reconstruct-xr.html"
        page.route(url + "*", lambda route: route.fulfill(body=PAGE.read_text(), content_type="text/html"))
        page.goto(f"{url}?stereo={int(stereo)}")
        page.wait_for_function("() => window.pageReady === true", timeout=30_000)
        return page, log

    return open_page


def _check(scores: list, log: PageLog) -> None:
    for s in scores:
        assert s["psnr_db"] >= 35.0 and s["flip_mean"] <= 0.02, (s, str(log))
        assert s["alpha_err_mean"] < 1.0, s  # coverage: the same pixels covered (and keyed) as in the browser
        # the two differ only where a pixel centre falls on an edge (the quad's, the tag's, a texel's) within float32
        assert s["off_by_more_than_8"] < 1e-3 * s["size"][0] * s["size"][1], s


def test_a_stereo_foveated_frame_matches_the_clients_xr_picture(xr_page) -> None:
    eye_w, eye_h = 480, 540  # the emulated Quest 3's eyes are 640x720 in a 1280x720 page: scaled up 4/3
    frame = np.concatenate([_scene(eye_h, eye_w, 1), _scene(eye_h, eye_w, 2)], axis=1)
    layout = FoveationLayout.for_frame(2 * eye_w, eye_h, 2, FoveationSettings())
    assert layout is not None
    packed = foveation.pack(frame, layout)
    frametag.stamp(packed, 4242)
    page, log = xr_page(stereo=True)
    result = _draw_in_browser(page, packed, 2, layout, "immersive-vr")
    assert result["blendMode"] == "opaque"
    scores = _compare(result, packed, 2, layout, BLACK)
    _check(scores, log)
    assert all(s["uncovered_share"] > 0.02 for s in scores), "the reprojection left a border uncovered"


@pytest.mark.parametrize("mode", ["immersive-vr", "immersive-ar"])
def test_a_mono_frame_matches_the_clients_xr_picture(xr_page, mode: str) -> None:
    picture = _scene(450, 800, 3)  # one 1280x720 view: scaled up 1.6x
    frametag.stamp(picture, 77)
    page, log = xr_page(stereo=False)
    result = _draw_in_browser(page, picture, 1, None, mode)
    assert result["blendMode"] == ("opaque" if mode == "immersive-vr" else "alpha-blend")
    scores = _compare(result, picture, 1, None, BLACK if mode == "immersive-vr" else None)
    _check(scores, log)
