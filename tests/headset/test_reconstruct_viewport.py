"""Content boxes and depth reprojection in the fake headset's reconstruction (issue 28; headset/score/viewport.py,
depth_mesh.py, reconstruct.py): known answers for a box at its offset, an eye left out, a plane at 2 m under a
sideways step, a rotation-only change against the rotation method, and the refusals of what cannot be placed."""

from __future__ import annotations

import base64
import math
import zlib

import numpy as np
import pytest

from headset.score.reconstruct import EyeView, reconstruct_eye
from headset.score.viewport import (
    FAR_M,
    Placement,
    ViewportError,
    encode_depth,
    filled_depth,
    parse_depth,
    parse_viewport,
)

BLACK = (0.0, 0.0, 0.0, 1.0)
IDENTITY_Q = (0.0, 0.0, 0.0, 1.0)


def _projection(width_px: int, height_px: int, fovy_deg: float = 90.0) -> np.ndarray:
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


def _yaw(deg: float) -> tuple[float, float, float, float]:
    h = math.radians(deg) / 2
    return (0.0, math.sin(h), 0.0, math.cos(h))


def _pattern(h: int, w: int, seed: int = 1) -> np.ndarray:
    """Smooth enough that a sub-pixel interpolation difference stays small, varied enough that a shift shows."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    rgb = np.stack([128 + 100 * np.sin(x / 7.0), 128 + 100 * np.cos(y / 5.0), 128 + 100 * np.sin((x + y) / 9.0)], -1)
    return np.rint(rgb).astype(np.uint8)


def test_a_box_is_drawn_at_its_offset_and_nothing_elsewhere() -> None:
    eye_w, eye_h = 320, 240
    video = np.zeros((120, 400, 3), np.uint8)
    content = np.random.default_rng(3).integers(20, 256, (90, 70, 3), dtype=np.uint8)
    video[10:100, 300:370] = content  # where the server put the box's pixels, at the eye's density
    viewport = {0: Placement(box=(120, 50, 70, 90), video=(300, 10, 70, 90))}
    view = EyeView(eye_w, eye_h, _projection(eye_w, eye_h), IDENTITY_Q, IDENTITY_Q)
    for mode, background in (("opaque", (0.2, 0.4, 0.6, 1.0)), ("alpha-blend", None)):
        view = EyeView(eye_w, eye_h, _projection(eye_w, eye_h), IDENTITY_Q, IDENTITY_Q, blend_mode=mode)
        shown = reconstruct_eye(video, 0, 2, None, view, "none", background, viewport=viewport)
        inside = np.zeros((eye_h, eye_w), bool)
        inside[50:140, 120:190] = True
        if mode == "opaque":
            assert np.array_equal(np.rint(shown.rgb[inside] * 255), content.reshape(-1, 3).astype(np.float32))
            assert np.allclose(shown.rgb[~inside], np.rint(np.array(background[:3]) * 255) / 255)
            assert np.array_equal(shown.alpha > 0, inside)
        else:
            assert np.all(shown.alpha[~inside] == 0) and np.all(shown.rgb[~inside] == 0)
            assert np.all(shown.alpha[inside] == 1.0)  # the content is never black: fully kept
        assert shown.valid.all()  # no tag strip in a box


def test_an_eye_left_out_of_the_viewport_shows_nothing() -> None:
    view = EyeView(64, 48, _projection(64, 48), IDENTITY_Q, IDENTITY_Q)
    video = np.full((48, 128, 3), 200, np.uint8)
    shown = reconstruct_eye(video, 1, 2, None, view, "rotation", BLACK, viewport={})
    assert np.all(shown.rgb == 0) and np.all(shown.alpha == 0) and shown.valid.all()


def test_a_box_at_half_density_is_scaled_up_to_its_place() -> None:
    eye_w, eye_h = 200, 160
    video = np.zeros((100, 100, 3), np.uint8)
    video[20:60, 30:70] = _pattern(40, 40)
    viewport = {0: Placement(box=(40, 60, 80, 80), video=(30, 20, 40, 40))}
    view = EyeView(eye_w, eye_h, _projection(eye_w, eye_h), IDENTITY_Q, IDENTITY_Q)
    shown = reconstruct_eye(video, 0, 1, None, view, "none", BLACK, viewport=viewport)
    # eye pixel (63, 43)'s centre is 3.5 px into the box: 1.75 texels into the rect at half density, texel
    # coordinate 1.25 (centres at integers): 3/4 of texel 1 and 1/4 of texel 2 along each axis
    got = np.rint(shown.rgb[60 + 3, 40 + 3] * 255)
    expected = 0.75 * (0.75 * _pattern(40, 40)[1, 1] + 0.25 * _pattern(40, 40)[1, 2]) + 0.25 * (
        0.75 * _pattern(40, 40)[2, 1] + 0.25 * _pattern(40, 40)[2, 2]
    )
    assert np.all(np.abs(got - expected) <= 1.0)
    assert np.all(shown.alpha[60:140, 40:120] == 1) and shown.alpha.sum() == 80 * 80


def _plane_depth(rows: int, cols: int, z_m: float) -> np.ndarray:
    return np.full((rows, cols), z_m)


@pytest.mark.parametrize("convention", ["unity", "webxr"])
def test_depth_reprojection_of_a_plane_at_2_m_shifts_by_f_t_over_z(convention: str) -> None:
    eye_w, eye_h, shift_px, z_m = 320, 240, 8, 2.0
    projection = _projection(eye_w, eye_h)
    f_px = projection[0, 0] * eye_w / 2
    t_m = shift_px * z_m / f_px  # the head steps right by this much
    picture = _pattern(eye_h, eye_w)
    view = EyeView(
        eye_w,
        eye_h,
        projection,
        IDENTITY_Q,
        IDENTITY_Q,
        convention=convention,
        rendered_position_m=(0.3, 1.6, -0.2),
        display_position_m=(0.3 + t_m, 1.6, -0.2),
    )
    shown = reconstruct_eye(picture, 0, 1, None, view, "depth", BLACK, depth_m=_plane_depth(32, 32, z_m))
    got = np.rint(shown.rgb * 255)
    # the picture moves left by shift_px: the shown column x is the rendered column x + shift_px
    expected = picture[:, shift_px:].astype(np.float32)
    inner = (slice(20, eye_h - 20), slice(20, eye_w - shift_px - 20))
    assert np.abs(got[:, : eye_w - shift_px][inner] - expected[inner]).max() <= 2.0
    assert not shown.alpha[:, eye_w - shift_px + 1 :].any()  # the right edge uncovered
    assert shown.alpha[:, : eye_w - shift_px - 1].all()


def test_depth_with_a_rotation_only_change_is_the_rotation_method() -> None:
    eye_w, eye_h = 320, 240
    picture = _pattern(eye_h, eye_w, 2)
    view = EyeView(eye_w, eye_h, _projection(eye_w, eye_h), _yaw(4.0), _yaw(1.0), rendered_position_m=(0, 1.6, 0))
    view = EyeView(**{**view.__dict__, "display_position_m": (0, 1.6, 0)})
    rot = reconstruct_eye(picture, 0, 1, None, view, "rotation", BLACK)
    dep = reconstruct_eye(picture, 0, 1, None, view, "depth", BLACK, depth_m=_plane_depth(32, 32, 1.5))
    both = (rot.alpha > 0) & (dep.alpha > 0)
    assert abs(int((rot.alpha > 0).sum()) - int((dep.alpha > 0).sum())) <= eye_h  # one column of edge pixels
    assert np.abs(rot.rgb[both] - dep.rgb[both]).max() <= 2 / 255


def test_depth_reprojection_with_a_box_and_a_step_moves_the_box() -> None:
    eye_w, eye_h, shift_px, z_m = 320, 240, 10, 2.0
    projection = _projection(eye_w, eye_h)
    t_m = shift_px * z_m / (projection[0, 0] * eye_w / 2)
    video = np.zeros((80, 200, 3), np.uint8)
    video[:60, 100:180] = _pattern(60, 80)
    viewport = {0: Placement(box=(100, 90, 80, 60), video=(100, 0, 80, 60))}
    view = EyeView(eye_w, eye_h, projection, IDENTITY_Q, IDENTITY_Q, display_position_m=(t_m, 0.0, 0.0))
    depth = _plane_depth(16, 16, z_m)
    depth[:4, :4] = 0  # empty cells take their neighbours' depth
    shown = reconstruct_eye(video, 0, 1, None, view, "depth", BLACK, viewport=viewport, depth_m=depth)
    cols = np.flatnonzero(shown.alpha.any(axis=0))
    rows = np.flatnonzero(shown.alpha.any(axis=1))
    assert (cols[0], cols[-1]) == (100 - shift_px, 179 - shift_px) and (rows[0], rows[-1]) == (90, 149)


def test_filled_depth_takes_the_nearest_surface_or_the_far_plane() -> None:
    g = np.zeros((3, 4))
    g[0, 0], g[2, 3] = 1.0, 3.0
    f = filled_depth(g)
    assert f[0, 1] == 1.0 and f[2, 2] == 3.0 and f[1, 2] == 3.0 and f[1, 1] == 1.0
    assert np.all(filled_depth(np.zeros((2, 2))) == FAR_M)


def test_the_depth_grid_round_trips_in_millimetres() -> None:
    g = np.array([[0.0, 1.2344], [65.535, 2.0]])
    (back,) = parse_depth(encode_depth([g]), 1)
    assert np.array_equal(back, np.array([[0.0, 1.234], [65.535, 2.0]]))


GOOD = {"eye": 0, "box": [10, 10, 40, 30], "video": [64, 0, 40, 30]}


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        ("box", "viewport 'box' is not a list"),
        ([[1]], "viewport[0] [1] is not an object"),
        ([{**GOOD, "eye": 2}], "viewport[0].eye 2 is not an eye of this 2-eye stream"),
        ([GOOD, GOOD], "eye 0 placed twice"),
        ([{**GOOD, "box": [10, 10, 40]}], "viewport[0].box [10, 10, 40] is not [x, y, w, h]"),
        ([{**GOOD, "box": [10, 10, 40.5, 30]}], "is not four whole pixels"),
        ([{**GOOD, "box": [10, 10, 0, 30]}], "w, h >= 1"),
        ([{**GOOD, "video": [-1, 0, 40, 30]}], "x, y must be >= 0"),
        # a box may reach a quarter of the eye past each edge (80 x 60 px here), no farther
        ([{**GOOD, "box": [-81, 10, 40, 30]}], "viewport[0].box [-81, 10, 40, 30] is outside the 320x240 eye"),
        ([{**GOOD, "box": [370, 10, 40, 30]}], "viewport[0].box [370, 10, 40, 30] is outside the 320x240 eye"),
        ([{**GOOD, "box": [10, -61, 40, 30]}], "(+80/60 px overscan)"),
        ([{**GOOD, "box": [10, 271, 40, 30]}], "is outside the 320x240 eye"),
        ([{**GOOD, "video": [200, 0, 40, 30]}], "is outside the 224x120 video frame"),
        ([{**GOOD, "video": [64, 0, 40, 60]}], "video 40x60 is not the box 40x30 at one density"),
    ],
)
def test_a_box_that_cannot_be_placed_is_refused_in_one_line(raw, message: str) -> None:
    with pytest.raises(ViewportError) as err:
        parse_viewport(raw, 2, (320, 240), (224, 120))
    assert message in str(err.value) and "\n" not in str(err.value), str(err.value)


@pytest.mark.parametrize("box", [[-80, 10, 40, 30], [360, 10, 40, 30], [-80, -60, 480, 360], [300, 250, 40, 30]])
def test_a_box_past_the_eye_edge_within_the_overscan_is_placed(box: list[int]) -> None:
    placed = parse_viewport([{**GOOD, "box": box}], 2, (320, 240), (224, 120))
    assert placed is not None and placed[0].box == tuple(box)


def test_boxes_with_a_foveation_layout_are_refused_as_the_web_client_refuses_them() -> None:
    layout = {"views": 2, "eye": [320, 240], "centre": [160, 120], "packed": [240, 180]}
    with pytest.raises(ViewportError, match="content boxes are never packed"):
        parse_viewport([GOOD], 2, (320, 240), (224, 120), foveation=layout)
    assert parse_viewport(None, 2, (320, 240), (224, 120), foveation=layout) is None  # whole packed eyes


def test_a_good_viewport_parses_and_absent_is_none() -> None:
    assert parse_viewport(None, 2, (320, 240), (224, 120)) is None
    got = parse_viewport(
        [GOOD, {**GOOD, "eye": 1, "video": [110, 0, 80, 60], "box": [0, 0, 80, 60]}], 2, (320, 240), (224, 120)
    )
    assert got[0] == Placement((10, 10, 40, 30), (64, 0, 40, 30)) and got[1].video == (110, 0, 80, 60)


def _bad_checksum(raw: bytes) -> str:
    """``raw`` zlib-compressed with a wrong Adler-32 (its last four bytes)."""
    z = bytearray(zlib.compress(raw))
    z[-1] ^= 0x01
    return base64.b64encode(bytes(z)).decode()


def _depth_raw(**kw) -> dict:
    raw = encode_depth([np.ones((4, 3)), np.ones((4, 3))])
    return {**raw, **kw}


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        (_depth_raw(format="png"), "depth.format 'png'"),
        (_depth_raw(cols=4), "holds 24 bytes, not 4x4 uint16"),
        (_depth_raw(rows=0), "depth.rows 0 is not a whole number"),
        (_depth_raw(eyes=[_depth_raw()["eyes"][0]]), "one grid for each of the 2 eyes"),
        (_depth_raw(eyes=["!!", "!!"]), "depth.eyes[0] is not base64 of zlib data"),
        (_depth_raw(eyes=[base64.b64encode(b"raw").decode()] * 2), "is not base64 of zlib data"),
        (_depth_raw(eyes=[base64.b64encode(zlib.compress(b"\0" * 25)).decode()] * 2), "holds 25 bytes"),
        (_depth_raw(eyes=[_bad_checksum(b"\1" * 24)] * 2), "is not base64 of zlib data"),
    ],
)
def test_a_depth_grid_of_the_wrong_size_is_refused_in_one_line(raw, message: str) -> None:
    with pytest.raises(ViewportError) as err:
        parse_depth(raw, 2)
    assert message in str(err.value) and "\n" not in str(err.value), str(err.value)
