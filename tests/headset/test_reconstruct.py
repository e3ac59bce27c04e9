"""The shown picture rebuilt as the web client's XR path draws it (headset/score/reconstruct.py): known answers for
the identity, a bilinear upscale, foveation, a pure yaw and the display's blend modes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from headset.score.reconstruct import EyeView, reconstruct_eye, reprojection_matrix
from server.protocol import foveation, frametag
from server.protocol.convention import WEBXR
from server.protocol.foveation import FoveationLayout, FoveationSettings

BLACK = (0.0, 0.0, 0.0, 1.0)
#: the XR layer stores 8 bits a channel: a value within half a step of the exact one
LSB = 1 / 255
IDENTITY_Q = (0.0, 0.0, 0.0, 1.0)


def _projection(width_px: int, height_px: int, fovy_deg: float = 90.0) -> np.ndarray:
    """A symmetric OpenGL perspective (math notation), near 0.05 m, far 100 m."""
    f = 1.0 / math.tan(math.radians(fovy_deg) / 2)
    n, far = 0.05, 100.0
    return np.array(
        [
            [f * height_px / width_px, 0, 0, 0],
            [0, f, 0, 0],
            [0, 0, (far + n) / (n - far), 2 * far * n / (n - far)],
            [0, 0, -1, 0],
        ]
    )


def _view(width_px: int, height_px: int, rendered=IDENTITY_Q, display=IDENTITY_Q, **kw) -> EyeView:
    return EyeView(width_px, height_px, _projection(width_px, height_px), rendered, display, **kw)


def _yaw(deg: float) -> tuple[float, float, float, float]:
    h = math.radians(deg) / 2
    return (0.0, math.sin(h), 0.0, math.cos(h))


def _pitch(deg: float) -> tuple[float, float, float, float]:
    h = math.radians(deg) / 2
    return (math.sin(h), 0.0, 0.0, math.cos(h))


def _pattern(h: int, w: int, seed: int = 1) -> np.ndarray:
    """Noise: every texel differs from its neighbours, so any sampling offset shows."""
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def _tag_box(picture_h: int, picture_w: int) -> tuple[int, int]:
    """(rows, columns) of the picture that the client draws black: the tag strip plus one block (xr_renderer.js)."""
    b = frametag.block_side_px(picture_h)
    return 2 * b, (frametag.N_BLOCKS + 1) * b


@pytest.mark.parametrize("method", ["none", "rotation"])
def test_identity_gives_the_picture_back_except_the_tag_strip(method: str) -> None:
    eye_w, eye_h = 320, 240
    picture = _pattern(eye_h, 2 * eye_w)
    tag_rows, tag_cols = _tag_box(eye_h, 2 * eye_w)
    for eye in (0, 1):
        shown = reconstruct_eye(picture, eye, 2, None, _view(eye_w, eye_h), method, BLACK)
        assert shown.rgb.shape == (eye_h, eye_w, 3) and shown.rgb.dtype == np.float32
        src = picture[:, eye * eye_w : (eye + 1) * eye_w].astype(np.float32) / 255
        expected_valid = np.ones((eye_h, eye_w), bool)
        if eye == 0:
            expected_valid[:tag_rows, :tag_cols] = False
            src[:tag_rows, :tag_cols] = 0.0  # drawn black
        assert np.array_equal(shown.valid, expected_valid)
        assert np.abs(shown.rgb - src).max() < 1e-6
        assert np.array_equal(np.rint(shown.rgb * 255), np.rint(src * 255))
        assert np.all(shown.alpha == 1.0)


def test_a_2x_upscale_is_gl_linear_with_texel_centres_at_half_pixels() -> None:
    pic_w, pic_h = 600, 240  # mono; the tag strip takes the top-left 264x16
    picture = np.zeros((pic_h, pic_w, 3), np.uint8)
    k, m = 200, 500  # a 2x2 patch far from the tag
    picture[k : k + 2, m : m + 2, 0] = [[0, 160], [80, 240]]
    picture[-1, -1] = (255, 128, 0)  # the bottom-right corner texel: clamped to the edge
    shown = reconstruct_eye(picture, 0, 1, None, _view(2 * pic_w, 2 * pic_h), "none", BLACK)
    red = shown.rgb[..., 0] * 255  # whole 8-bit steps, as the XR layer stores them
    # output pixel 2k+1 sits at texel coordinate k + 0.25: weights 0.75 / 0.25 along each axis
    assert red[2 * k + 1, 2 * m + 1] == pytest.approx(0.5625 * 0 + 0.1875 * 160 + 0.1875 * 80 + 0.0625 * 240, abs=1e-3)
    assert red[2 * k + 1, 2 * m + 1] == pytest.approx(60.0, abs=1e-3)
    # 2k+2 sits at k + 0.75 (0.25 of row k, 0.75 of row k+1), 2m+2 at m + 0.75: 180
    assert red[2 * k + 2, 2 * m + 2] == pytest.approx(0.0625 * 0 + 0.1875 * 160 + 0.1875 * 80 + 0.5625 * 240, abs=1e-3)
    # the pixel before the patch: 0.25 of column m, 0.75 of m - 1 (black): 5
    assert red[2 * k + 1, 2 * m - 1] == pytest.approx(0.25 * (0.75 * 0 + 0.25 * 80), abs=1e-3)
    # the last output pixel maps to pic - 0.25, past the last texel centre: clamped to it, not blended with black
    assert shown.rgb[-1, -1] * 255 == pytest.approx([255, 128, 0], abs=1e-3)
    assert shown.rgb[-2, -2] * 255 == pytest.approx(np.rint(np.array([255, 128, 0]) * 0.75 * 0.75), abs=1e-3)


def test_an_upscale_matches_an_independent_bilinear_everywhere_but_the_tag() -> None:
    pic_w, pic_h, out_w, out_h = 400, 200, 1000, 700  # scale 2.5 x 3.5
    picture = _pattern(pic_h, pic_w, seed=3)
    shown = reconstruct_eye(picture, 0, 1, None, _view(out_w, out_h), "none", BLACK)
    # texel coordinate of output pixel j: (j + 0.5) * pic / out - 0.5, clamped to [0, pic - 1]
    x = np.clip((np.arange(out_w) + 0.5) * pic_w / out_w - 0.5, 0, pic_w - 1)
    y = np.clip((np.arange(out_h) + 0.5) * pic_h / out_h - 0.5, 0, pic_h - 1)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    x1, y1 = np.minimum(x0 + 1, pic_w - 1), np.minimum(y0 + 1, pic_h - 1)
    fx, fy = (x - x0)[None, :, None], (y - y0)[:, None, None]
    p = picture.astype(float)
    expected = (
        p[y0][:, x0] * (1 - fx) * (1 - fy)
        + p[y0][:, x1] * fx * (1 - fy)
        + p[y1][:, x0] * (1 - fx) * fy
        + p[y1][:, x1] * fx * fy
    ) / 255
    diff = np.abs(shown.rgb - expected)
    diff[~shown.valid] = 0
    assert diff.max() <= LSB / 2 + 1e-6
    assert (~shown.valid).sum() > 0 and np.all(shown.rgb[~shown.valid] == 0)


def test_an_eye_never_samples_the_other_eyes_half() -> None:
    eye_w, eye_h = 300, 200
    picture = np.zeros((eye_h, 2 * eye_w, 3), np.uint8)
    picture[:, :eye_w, 0] = 255  # left eye red
    picture[:, eye_w:, 2] = 255  # right eye blue
    for eye, channel in ((0, 0), (1, 2)):
        shown = reconstruct_eye(picture, eye, 2, None, _view(3 * eye_w, 3 * eye_h), "none", BLACK)
        other = 2 - channel
        assert shown.rgb[..., other].max() == 0.0, f"eye {eye} shows the other eye's colour"
        assert np.all(shown.rgb[shown.valid][:, channel] == 1.0)


def test_a_foveated_frame_unpacks_to_the_original_in_the_centre() -> None:
    eye_w, eye_h = 640, 480
    y, x = np.mgrid[0:eye_h, 0:eye_w]
    smooth = np.stack([x * 255 // (eye_w - 1), y * 255 // (eye_h - 1), (x + y) * 255 // (eye_w + eye_h)], -1)
    frame = np.concatenate([smooth, smooth[:, ::-1]], axis=1).astype(np.uint8)
    layout = FoveationLayout.for_frame(2 * eye_w, eye_h, 2, FoveationSettings())
    assert layout is not None
    packed = foveation.pack(frame, layout)
    assert packed.shape[1] < frame.shape[1]
    reference = foveation.unpack(packed, layout)
    rows, cols = foveation.centre_box(layout)
    tag_rows, tag_cols = _tag_box(*packed.shape[:2])
    for eye in (0, 1):
        shown = reconstruct_eye(packed, eye, 2, layout, _view(eye_w, eye_h), "none", BLACK)
        got = shown.rgb * 255
        src = frame[:, eye * eye_w : (eye + 1) * eye_w].astype(np.float32)
        assert np.abs(got[rows, cols] - src[rows, cols]).max() < 1e-3, "the centre, pixel for pixel"
        err = np.abs(got - src)[shown.valid]
        assert err.mean() < 0.5 and err.max() <= 3.0, (err.mean(), err.max())
        ref = reference[:, eye * eye_w : (eye + 1) * eye_w].astype(np.float32)
        assert np.abs(np.rint(got) - ref)[shown.valid].max() <= 1.0, "the same sampling as foveation.unpack"
        if eye == 0:
            # the masked strip is the packed frame's tag box, unpacked to the eye's periphery scale
            assert not shown.valid[
                : int(layout.y.eye_from_packed(tag_rows)) - 1, : int(layout.x.eye_from_packed(tag_cols)) - 1
            ].any()
        else:
            assert shown.valid.all()


@pytest.mark.parametrize(("convention", "sign"), [("unity", -1), ("webxr", 1)])
def test_a_pure_yaw_shifts_the_picture_by_the_focal_length(convention: str, sign: int) -> None:
    """A positive yaw turns the head right in Unity (the picture moves left) and left in WebXR (it moves right)."""
    w, h, yaw_deg = 800, 600, 6.0
    picture = np.zeros((h, w, 3), np.uint8)
    picture[:, w // 2 - 1 : w // 2 + 1] = 255  # a vertical line through the centre
    view = _view(w, h, IDENTITY_Q, _yaw(yaw_deg), convention=convention)
    shown = reconstruct_eye(picture, 0, 1, None, view, "rotation", (0.2, 0.3, 0.4, 1.0))
    expected_px = sign * view.projection[0, 0] * math.tan(math.radians(yaw_deg)) * w / 2
    for r in (h // 4, h // 2, 3 * h // 4):  # a vertical line stays vertical under a yaw
        lum = shown.rgb[r, :, 0] * shown.alpha[r]  # the line, not the background
        centroid = (lum * (np.arange(w) + 0.5)).sum() / lum.sum()
        assert centroid - w / 2 == pytest.approx(expected_px, abs=0.25), (r, centroid)
    # the quad's side edges (at +-atan(1 / f) from the view axis) turn by the yaw too: the border it no longer covers
    # shows the background, with alpha 0 (its top and bottom edges tilt: keystone; the middle rows are clear of it)
    f = view.projection[0, 0]
    edges_px = [(f * math.tan(sign * math.radians(yaw_deg) + e * math.atan(1 / f)) + 1) * w / 2 for e in (-1, 1)]
    centres = np.arange(w) + 0.5
    inside = (centres > edges_px[0] + 0.01) & (centres < edges_px[1] - 0.01)
    outside = (centres < edges_px[0] - 0.01) | (centres > edges_px[1] + 0.01)
    assert outside.sum() > 50
    middle = slice(h // 4, 3 * h // 4)
    assert np.all(shown.alpha[middle][:, inside] == 1.0) and np.all(shown.alpha[:, outside] == 0.0)
    assert np.allclose(shown.rgb[:, outside], (0.2, 0.3, 0.4), atol=LSB / 2)


def test_a_pitch_moves_the_picture_vertically_and_the_matrix_is_the_clients() -> None:
    w, h = 640, 640
    picture = np.zeros((h, w, 3), np.uint8)
    picture[h // 2 - 1 : h // 2 + 1] = 255  # a horizontal line
    view = _view(w, h, IDENTITY_Q, _pitch(5.0), convention="webxr")  # WebXR: positive pitch looks up
    shown = reconstruct_eye(picture, 0, 1, None, view, "rotation", BLACK)
    lum = shown.rgb[:, w // 2, 0]
    centroid = (lum * (np.arange(h) + 0.5)).sum() / lum.sum()
    expected_px = view.projection[1, 1] * math.tan(math.radians(5.0)) * h / 2
    assert centroid - h / 2 == pytest.approx(expected_px, abs=0.25), "looking up moves the picture down"
    # reprojection.js: M = P R(conj(q_display) q_rendered) P^-1; with no change M is the identity
    assert np.allclose(reprojection_matrix(_view(w, h, _yaw(10), _yaw(10)), "rotation"), np.eye(4))
    assert np.array_equal(reprojection_matrix(view, "none"), np.eye(4))


def test_unity_and_webxr_quaternions_of_the_same_poses_give_the_same_picture() -> None:
    """The fake headset's Unity poses and the web client's WebXR ones (z mirrored, docs/conventions.md)."""
    w, h = 400, 300
    picture = _pattern(h, w, seed=5)
    rng = np.random.default_rng(11)
    for _ in range(3):
        q_r = tuple(rng.normal(size=4))
        q_d = tuple(np.asarray(q_r) + rng.normal(scale=0.05, size=4))
        mirror = WEBXR.orientation_from_unity
        unity = reconstruct_eye(picture, 0, 1, None, _view(w, h, q_r, q_d), "rotation", BLACK)
        webxr = reconstruct_eye(
            picture, 0, 1, None, _view(w, h, mirror(q_r), mirror(q_d), convention="webxr"), "rotation", BLACK
        )
        assert 0.5 < unity.alpha.mean() < 1.0
        assert np.array_equal(unity.alpha, webxr.alpha) and np.abs(unity.rgb - webxr.rgb).max() <= LSB


def test_alpha_blend_keys_black_and_is_premultiplied() -> None:
    w, h = 600, 200
    picture = np.zeros((h, w, 3), np.uint8)
    picture[100:, 100:200] = (0, 255, 0)
    picture[100:, 300:400] = (0, 0, round(0.065 * 255))  # the key's midpoint: smoothstep(0.03, 0.10, 0.065) = 0.5
    shown = reconstruct_eye(picture, 0, 1, None, _view(w, h), "none", None)
    assert np.all(shown.alpha[:100, 250] == 0.0) and np.all(shown.rgb[:100, 250] == 0.0), "black is see-through"
    assert np.all(shown.alpha[150, 120:180] == 1.0)
    assert shown.rgb[150, 150] == pytest.approx([0, 1, 0])
    t = (round(0.065 * 255) / 255 - 0.03) / 0.07
    key = t * t * (3 - 2 * t)
    assert shown.alpha[150, 350] == pytest.approx(key, abs=LSB / 2)
    assert shown.rgb[150, 350, 2] == pytest.approx(key * round(0.065 * 255) / 255, abs=LSB / 2), "premultiplied"
    # the tag strip is black, so keyed out too; and not valid
    assert np.all(shown.alpha[~shown.valid] == 0.0)
    # additive: drawn as it is (black adds no light), the key as the coverage
    additive = reconstruct_eye(picture, 0, 1, None, _view(w, h, blend_mode="additive"), "none", None)
    assert additive.rgb[150, 350, 2] == pytest.approx(round(0.065 * 255) / 255, abs=1e-6)
    assert additive.alpha[150, 350] == pytest.approx(key, abs=LSB / 2)


def test_a_large_eye_reconstructs() -> None:
    """A Quest 3 class eye from a small stream, reprojected: the shapes, coverage and valid mask are whole."""
    w, h = 2064, 2208
    picture = _pattern(300, 800)  # the tag box (33 blocks of 8 px) within the left eye
    shown = reconstruct_eye(picture, 1, 2, None, _view(w, h, _yaw(1), _pitch(1)), "rotation", BLACK)
    assert shown.rgb.shape == (h, w, 3) and shown.alpha.shape == shown.valid.shape == (h, w)
    assert 0.9 < shown.alpha.mean() < 1.0 and shown.valid.all()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"picture": np.zeros((10, 10), np.uint8)}, "picture must be an (H, W, 3) uint8"),
        ({"picture": np.zeros((10, 10, 3), np.float32)}, "picture must be an (H, W, 3) uint8"),
        ({"eye": 1, "eyes": 1}, "eye 1 of 1 eyes"),
        ({"eyes": 3}, "eyes must be 1 or 2"),
        ({"method": "warp"}, "method 'warp' is not one of none, rotation, depth"),
        ({"method": "depth"}, "method 'depth' needs this eye's depth grid"),
        ({"background_rgba": None, "view": _view(64, 48, blend_mode="opaque")}, "opaque display takes a background"),
        ({"background_rgba": (0, 0, 0, 2)}, "background_rgba (0, 0, 0, 2) must be four numbers in 0..1"),
        ({"view": _view(64, 48, display=(0, 0, 0, 0))}, "view.display_xyzw (0, 0, 0, 0) is not a non-zero"),
        ({"view": EyeView(64, 48, np.zeros((4, 4)), IDENTITY_Q, _yaw(1))}, "view.projection must be an invertible"),
        ({"view": EyeView(0, 48, _projection(64, 48), IDENTITY_Q, IDENTITY_Q)}, "view size 0x48 must be positive"),
        ({"view": _view(64, 48, convention="opengl", display=_yaw(1))}, "view.convention 'opengl'"),
        ({"layout": FoveationLayout.for_frame(1280, 480, 2, FoveationSettings())}, "the foveation layout (2 eyes"),
    ],
)
def test_bad_input_is_one_clear_line(kwargs: dict, message: str) -> None:
    args = {
        "picture": np.zeros((48, 640, 3), np.uint8),
        "eye": 0,
        "eyes": 1,
        "layout": None,
        "view": _view(64, 48),
        "method": "rotation",
        "background_rgba": BLACK,
    }
    args.update(kwargs)
    with pytest.raises(ValueError) as err:
        reconstruct_eye(**args)
    text = str(err.value)
    assert text.startswith("reconstruct_eye: ") and message in text and "\n" not in text, text
