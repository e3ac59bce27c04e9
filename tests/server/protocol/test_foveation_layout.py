"""Foveated encoding's layout and its numpy reference (server/protocol/foveation.py): the round trip of a test
pattern, the map and its inverse, what the wire carries and what it refuses."""

from __future__ import annotations

import numpy as np
import pytest

from server.protocol import foveation, frametag
from server.protocol.errors import ProtocolError
from server.protocol.foveation import AxisLayout, FoveationLayout, FoveationSettings


def _pattern(height: int, width: int) -> np.ndarray:
    """Smooth colour gradients (what the periphery can keep) with a fine checkerboard in the centre."""
    y, x = np.mgrid[0:height, 0:width]
    img = np.stack([x * 255 // max(1, width - 1), y * 255 // max(1, height - 1), (x + y) % 256], axis=-1)
    return img.astype(np.uint8)


def _tag_at(img: np.ndarray, top: int, left: int, h: int, number: int) -> None:
    frametag.stamp(img[top : top + h, left:], number)


def _tag_from(img: np.ndarray, top: int, left: int, h: int) -> int | None:
    return frametag.decode(img[top : top + h, left:])


@pytest.mark.parametrize(("views", "width", "height"), [(1, 640, 480), (2, 2880, 936), (2, 4128, 2208)])
def test_round_trip_keeps_the_centre_and_tags_at_the_centre_and_near_an_edge(views, width, height):
    layout = FoveationLayout.for_frame(width, height, views, FoveationSettings())
    assert layout is not None
    ew, eh = layout.eye_size
    img = np.zeros((height, width, 3), np.uint8)
    for k in range(views):
        eye = img[:, k * ew : (k + 1) * ew]
        eye[:] = _pattern(eh, ew)
        tag_h = 96  # blocks of 8 px: 4 px once the periphery is halved
        _tag_at(eye, eh // 2 - tag_h // 2, ew // 2 - 128, tag_h, 1000 + k)  # the centre
        _tag_at(eye, 8, 8, tag_h, 2000 + k)  # near the top-left edge, in the periphery
    packed = foveation.pack(img, layout)
    assert packed.shape == (layout.packed_size[1], layout.packed_size[0], 3)
    assert layout.pixel_fraction == pytest.approx(0.5625, abs=0.01)
    back = foveation.unpack(packed, layout)
    assert back.shape == img.shape
    rows, cols = foveation.centre_box(layout)
    for k in range(views):
        src, out = img[:, k * ew : (k + 1) * ew], back[:, k * ew : (k + 1) * ew]
        assert np.array_equal(out[rows, cols], src[rows, cols]), "the centre comes back untouched"
        assert _tag_from(out, eh // 2 - 48, ew // 2 - 128, 96) == 1000 + k
        assert _tag_from(out, 8, 8, 96) == 2000 + k
        # the periphery's smooth gradient survives within a few levels (away from the tags)
        periph = np.s_[eh // 2 + 60 : eh - 4, 4 : layout.x.edge_px - 4]
        err = np.abs(out[periph].astype(int) - src[periph].astype(int))[..., :2]
        assert err.max() <= 4, err.max()


def test_the_map_and_its_inverse():
    axis = AxisLayout(2064, 1032, 1548)
    assert (axis.edge_px, axis.packed_edge_px, axis.ratio) == (516, 258, 2)
    x = np.linspace(0, 2064, 1001)
    assert np.allclose(axis.eye_from_packed(axis.packed_from_eye(x)), x)
    assert axis.packed_from_eye(0.0) == 0.0 and axis.packed_from_eye(2064.0) == 1548.0
    assert axis.packed_from_eye(516.0) == 258.0 and axis.packed_from_eye(516.0 + 1032.0) == 258.0 + 1032.0
    # symmetric: the same from either end, so rows may count from the top or the bottom
    assert np.allclose(axis.packed_from_eye(2064 - x), 1548 - axis.packed_from_eye(x))


def test_settings_from_hello():
    assert FoveationSettings.parse(None) is None and FoveationSettings.parse(False) is None
    assert FoveationSettings.parse(True) == FoveationSettings()
    assert FoveationSettings.parse({"centre": 0.4, "edge_ratio": 3}) == FoveationSettings((0.4, 0.4), 3)
    assert FoveationSettings.parse({"centre": [0.45, 0.4]}).centre == (0.45, 0.4)
    for bad, what in [
        ("yes", "expected true, false or an object"),
        ({"centre": 0.1}, "not in 0.2..1"),
        ({"edge_ratio": 5}, "not an integer in 2..4"),
        ({"edge_ratio": 2.5}, "not an integer"),
        ({"centre": [0.5]}, "a number or two numbers"),
        ({"centre": [True, 0.5]}, "a number or two numbers"),
        ({"center": 0.5}, "unknown key 'center'"),
    ]:
        with pytest.raises(ProtocolError, match=what) as err:
            FoveationSettings.parse(bad)
        assert err.value.code == "bad_field" and err.value.ref == "foveation"


def test_frame_layout_on_the_wire():
    layout = FoveationLayout.for_frame(2880, 936, 2, FoveationSettings())
    wire = layout.to_json()
    assert wire == {"views": 2, "eye": [1440, 936], "centre": [720, 468], "packed": [1080, 702]}
    assert FoveationLayout.parse(wire) == layout
    for bad in [
        None,
        {"eye": [1440, 936]},
        {**wire, "views": 3},
        {**wire, "packed": [1080, 703]},
        {**wire, "packed": [1440, 702.0]},
    ]:
        with pytest.raises(ProtocolError):
            FoveationLayout.parse(bad)
    with pytest.raises(ProtocolError, match="whole ratio"):  # an edge shrunk 8 times: over the shader's 4
        FoveationLayout.parse({"eye": [1440, 936], "centre": [720, 468], "packed": [810, 702]})


def test_no_layout_when_the_packed_frame_cannot_carry_the_tag_or_gains_nothing():
    # a 256-wide eye (the narrowest a tag allows): packed to 192, too narrow for the tag
    assert FoveationLayout.for_frame(256, 480, 1, FoveationSettings()) is None
    assert FoveationLayout.for_frame(640, 480, 1, FoveationSettings((1.0, 1.0))) is None
