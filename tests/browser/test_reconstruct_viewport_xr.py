"""Content boxes and depth reprojection (issue 28) drawn by the web client's XR renderer in real Chromium
(reconstruct_xr_page.html: xr_renderer.js, reprojection.js, depth_mesh.js, viewport.js into an iwer WebXR session)
equal the fake headset's reconstruction (headset/score/reconstruct.py) of the same frame, boxes, depth grid and
poses: boxes at their place with rotation reprojection (also past the eye's edges), depth reprojection of a
translated and turned head with and without boxes, an eye left out; and the browser refuses the boxes and depth
grids the fake headset refuses."""

from __future__ import annotations

import base64
import math

import flip_evaluator
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from headset.score.reconstruct import EyeView, reconstruct_eye
from headset.score.viewport import encode_depth, parse_depth, parse_viewport
from server.protocol import frametag

from .harness import PageLog
from .test_reconstruct_matches_xr import _psnr_db, _scene, xr_page  # noqa: F401 (xr_page: the fixture)
from .test_viewport_js import DEPTHS, GOOD, LAYOUT, VIEWPORTS

pytestmark = [pytest.mark.browser, pytest.mark.slow]

BLACK = (0.0, 0.0, 0.0, 1.0)
DISPLAY = Rotation.from_euler("YX", [12.0, -4.0], degrees=True)
RENDERED = DISPLAY * Rotation.from_euler("YX", [-2.5, 1.5], degrees=True)
DISPLAY_AT = (0.0, 1.6, 0.0)
#: the head was predicted 4 cm left, 1.5 cm low and 3 cm back of where it is at the display time
RENDERED_AT = (-0.04, 1.585, 0.03)


def _video_with_boxes(eye_boxes: list[tuple], h: int, w: int) -> tuple[np.ndarray, list[dict]]:
    """A decoded frame with each (eye, box, video) rect filled by a scene, the rest black; the frame message's list."""
    frame = np.zeros((h, w, 3), np.uint8)
    for eye, _, (vx, vy, vw, vh) in eye_boxes:
        frame[vy : vy + vh, vx : vx + vw] = _scene(vh, vw, 10 + eye)
    frametag.stamp(frame, 99)
    return frame, [{"eye": e, "box": list(b), "video": list(v)} for e, b, v in eye_boxes]


def _depth_grids(eyes: int, rows: int = 24, cols: int = 20) -> list[np.ndarray]:
    """A slanted surface 1.2..2.6 m away with a nearer bump, and a corner with no surface."""
    out = []
    for eye in range(eyes):
        r, c = np.mgrid[0:rows, 0:cols] / np.array([rows, cols])[:, None, None]
        z = 1.2 + 1.4 * c + 0.1 * eye - 0.4 * np.exp(-((r - 0.5) ** 2 + (c - 0.4) ** 2) / 0.02)
        z[: rows // 4, : cols // 4] = 0.0
        out.append(z)
    return out


def _draw(page, picture: np.ndarray, eyes: int, mode: str, method: str, viewport, depth) -> dict:
    h, w = picture.shape[:2]
    rgba = np.concatenate([picture, np.full((h, w, 1), 255, np.uint8)], axis=-1)
    return page.evaluate(
        "(args) => window.drawOnce(args)",
        {
            "pictureB64": base64.b64encode(rgba.tobytes()).decode(),
            "width": w,
            "height": h,
            "eyes": eyes,
            "layout": None,
            "mode": mode,
            "renderedXYZW": RENDERED.as_quat().tolist(),
            "displayXYZW": DISPLAY.as_quat().tolist(),
            "method": method,
            "viewport": viewport,
            "depth": depth,
            "renderedPosition": list(RENDERED_AT),
            "displayPosition": list(DISPLAY_AT),
        },
    )


def _compare(result: dict, picture, eyes: int, method: str, viewport, depth_raw, background) -> list[dict]:
    fb = np.frombuffer(base64.b64decode(result["pixelsB64"]), np.uint8).reshape(result["height"], result["width"], 4)
    grids = None if depth_raw is None else parse_depth(depth_raw, eyes)
    out = []
    for index, view in enumerate(result["views"]):
        x, y, vw, vh = view["viewport"]
        drawn = fb[y : y + vh, x : x + vw][::-1].astype(np.float64)
        projection = np.asarray(view["projection"], np.float64).reshape(4, 4).T
        placements = parse_viewport(viewport, eyes, (vw, vh), (picture.shape[1], picture.shape[0]))
        eye = EyeView(
            vw,
            vh,
            projection,
            tuple(RENDERED.as_quat()),
            tuple(result["current"]),
            convention="webxr",
            blend_mode=result["blendMode"],
            rendered_position_m=RENDERED_AT,
            display_position_m=tuple(result["position"]),
            eye_offset_m=tuple(view["offset"]),
        )
        shown = reconstruct_eye(
            picture, index, eyes, None, eye, method, background, viewport=placements,
            depth_m=None if grids is None else grids[index],
        )  # fmt: skip
        ours_rgb, ours_alpha = shown.rgb.astype(np.float64) * 255, shown.alpha.astype(np.float64) * 255
        valid = shown.valid
        alpha_err = np.abs((255.0 if result["blendMode"] == "opaque" else ours_alpha) - drawn[..., 3])
        fov_y_deg = 2 * math.degrees(math.atan(1 / projection[1, 1]))
        _, flip_mean, _ = flip_evaluator.evaluate(
            drawn[..., :3] / 255, np.clip(ours_rgb / 255, 0, 1), "LDR", applyMagma=False,
            parameters={"ppd": vh / fov_y_deg},
        )  # fmt: skip
        out.append(
            {
                "eye": index,
                "size": (vw, vh),
                "psnr_db": _psnr_db(ours_rgb[valid], drawn[valid][:, :3]),
                "flip_mean": float(flip_mean),
                "alpha_err_mean": float(alpha_err.mean()),
                "covered_share": float((shown.alpha > 0).mean()),
                "off_by_more_than_8": int((np.abs(ours_rgb[valid] - drawn[valid][:, :3]).max(axis=1) > 8).sum()),
            }
        )
    return out


def _check(scores: list, log: PageLog) -> None:
    for s in scores:
        assert s["psnr_db"] >= 35.0 or s["flip_mean"] <= 0.02, (s, str(log))
        assert s["alpha_err_mean"] < 1.0, s
        # edges (the mesh's triangles, the box's, a texel's) where a pixel centre lies within float32 of them
        assert s["off_by_more_than_8"] < 3e-3 * s["size"][0] * s["size"][1], s


#: two 240x300 eye boxes at 3/4 density, side by side below the tag strip of a 400x280 frame
BOXES = [(0, (200, 180, 240, 300), (0, 40, 180, 225)), (1, (180, 200, 240, 300), (190, 40, 180, 225))]


def test_boxes_at_their_place_with_rotation_match_the_clients_xr_picture(xr_page) -> None:  # noqa: F811
    picture, viewport = _video_with_boxes(BOXES, 280, 400)
    page, log = xr_page(stereo=True)
    result = _draw(page, picture, 2, "immersive-vr", "rotation", viewport, None)
    scores = _compare(result, picture, 2, "rotation", viewport, None, BLACK)
    _check(scores, log)
    assert all(0.1 < s["covered_share"] < 0.25 for s in scores), scores  # the box, not the eye


@pytest.mark.parametrize("mode", ["immersive-vr", "immersive-ar"])
def test_depth_reprojection_of_boxes_matches_the_clients_xr_picture(xr_page, mode: str) -> None:  # noqa: F811
    picture, viewport = _video_with_boxes(BOXES, 280, 400)
    depth = encode_depth(_depth_grids(2))
    grids = parse_depth(depth, 2)
    page, log = xr_page(stereo=True)
    js_depth = {"rows": 24, "cols": 20, "eyes": [g.ravel().tolist() for g in grids]}
    result = _draw(page, picture, 2, mode, "depth", viewport, js_depth)
    background = BLACK if mode == "immersive-vr" else None
    scores = _compare(result, picture, 2, "depth", viewport, depth, background)
    _check(scores, log)
    rotation = _compare(result, picture, 2, "rotation", viewport, None, background)
    assert all(r["psnr_db"] < s["psnr_db"] - 3 for r, s in zip(rotation, scores, strict=True)), (rotation, scores)


#: the same boxes reaching past the emulated eyes' (640x720) edges, as the server renders the margin beyond an eye's
#: edge: the left eye's past its left and top, the right eye's past its right and bottom (within the overscan)
BOXES_PAST = [(0, (-100, -80, 240, 300), (0, 40, 180, 225)), (1, (500, 500, 240, 300), (190, 40, 180, 225))]


@pytest.mark.parametrize("method", ["rotation", "depth"])
def test_boxes_past_the_eye_edges_match_the_clients_xr_picture(xr_page, method: str) -> None:  # noqa: F811
    picture, viewport = _video_with_boxes(BOXES_PAST, 280, 400)
    depth = encode_depth(_depth_grids(2)) if method == "depth" else None
    js_depth = None
    if depth is not None:
        js_depth = {"rows": 24, "cols": 20, "eyes": [g.ravel().tolist() for g in parse_depth(depth, 2)]}
    page, log = xr_page(stereo=True)
    result = _draw(page, picture, 2, "immersive-vr", method, viewport, js_depth)
    assert [tuple(v["viewport"][2:]) for v in result["views"]] == [(640, 720)] * 2, result["views"]
    scores = _compare(result, picture, 2, method, viewport, depth, BLACK)
    _check(scores, log)
    if method == "rotation":  # depth moves the boxes by the head's translation too, and the test's is large
        # the part of each box inside its eye is drawn (about 140x220 of 640x720 each), the rest clipped
        assert all(0.03 < s["covered_share"] < 0.12 for s in scores), scores


def test_depth_reprojection_of_a_whole_mono_eye_matches(xr_page) -> None:  # noqa: F811
    picture = _scene(450, 800, 3)
    frametag.stamp(picture, 5)
    depth = encode_depth(_depth_grids(1, 16, 28))
    (grid,) = parse_depth(depth, 1)
    page, log = xr_page(stereo=False)
    result = _draw(
        page, picture, 1, "immersive-vr", "depth", None, {"rows": 16, "cols": 28, "eyes": [grid.ravel().tolist()]}
    )
    _check(_compare(result, picture, 1, "depth", None, depth, BLACK), log)


def test_an_eye_left_out_shows_nothing(xr_page) -> None:  # noqa: F811
    picture, viewport = _video_with_boxes(BOXES[1:], 280, 400)
    page, log = xr_page(stereo=True)
    result = _draw(page, picture, 2, "immersive-vr", "rotation", viewport, None)
    scores = _compare(result, picture, 2, "rotation", viewport, None, BLACK)
    _check(scores, log)
    assert scores[0]["covered_share"] == 0.0 and scores[1]["covered_share"] > 0.1


def test_a_frame_with_no_box_shows_nothing_in_either_eye(xr_page) -> None:  # noqa: F811
    """A content frame with no geometry (or content behind the viewer) comes with ``viewport: []``: the server's frame
    is empty, and both clients draw nothing in either eye (the background colour here, VR)."""
    picture, _ = _video_with_boxes(BOXES, 280, 400)
    page, log = xr_page(stereo=True)
    result = _draw(page, picture, 2, "immersive-vr", "rotation", [], None)
    scores = _compare(result, picture, 2, "rotation", [], None, BLACK)
    _check(scores, log)
    assert scores[0]["covered_share"] == scores[1]["covered_share"] == 0.0


def test_the_browser_refuses_what_the_fake_headset_refuses(xr_page) -> None:  # noqa: F811
    page, _ = xr_page(stereo=True)
    got = page.evaluate(
        "(args) => window.checkRefusals(args)",
        {
            "viewports": [{"raw": raw, "eyes": 2, "eye": [320, 240], "video": [224, 120]} for raw, _ in VIEWPORTS]
            + [{"raw": [GOOD], "eyes": 2, "eye": [320, 240], "video": [224, 120], "foveation": LAYOUT}],
            "depths": [{"raw": raw, "eyes": 2} for raw, _ in DEPTHS],
        },
    )
    packed = got["viewports"].pop()  # boxes are never packed: refused as the fake headset refuses them
    assert "content boxes are never packed" in packed.get("error", ""), packed
    for (raw, phrase), js in zip(VIEWPORTS + DEPTHS, got["viewports"] + got["depths"], strict=True):
        if phrase is None:
            assert "ok" in js, (raw, js)
        else:
            assert phrase in js.get("error", ""), (raw, js)
