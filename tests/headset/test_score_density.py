"""The seen-picture score's content density (headset.score.scoring.content_density): video pixels per eye pixel of
area on the reference's content, with known answers for a whole-eye stream, a foveated one and a content box."""

from __future__ import annotations

import numpy as np

from headset.score.reference import EyeSpec
from headset.score.scoring import content_density
from headset.score.viewport import Placement
from server.protocol.foveation import FoveationLayout, FoveationSettings

EYE_W, EYE_H = 1440, 936


def _spec() -> EyeSpec:
    return EyeSpec(EYE_W, EYE_H, np.eye(4), (0.0, 0.0, 0.0))


def _reference(rows: slice, cols: slice) -> np.ndarray:
    out = np.zeros((EYE_H, EYE_W, 3), np.float32)
    out[rows, cols] = 0.8
    return out


VALID = np.ones((EYE_H, EYE_W), bool)


def test_a_whole_eye_stream_at_a_quarter_per_axis_has_a_sixteenth_of_the_pixels() -> None:
    picture = np.zeros((234, 2 * 360, 3), np.uint8)  # two eyes at 0.25 of 1440x936
    ref = _reference(slice(300, 600), slice(500, 900))
    for eye in (0, 1):
        got = content_density(picture, eye, 2, None, None, _spec(), ref, VALID)
        assert got is not None and abs(got - 0.0625) < 1e-3, got


def test_foveation_keeps_the_centre_at_the_stream_density_and_thins_the_edge() -> None:
    eye_w, eye_h = 360, 234
    layout = FoveationLayout.for_frame(2 * eye_w, eye_h, 2, FoveationSettings())
    assert layout is not None
    picture = np.zeros((layout.y.packed_px, 2 * layout.x.packed_px, 3), np.uint8)
    centre = content_density(picture, 0, 2, layout, None, _spec(), _reference(slice(440, 500), slice(690, 750)), VALID)
    edge = content_density(picture, 0, 2, layout, None, _spec(), _reference(slice(0, 60), slice(0, 60)), VALID)
    assert centre is not None and abs(centre - 0.0625) < 2e-3, centre
    assert edge is not None and edge < 0.5 * centre, (edge, centre)


def test_a_content_box_counts_its_density_inside_and_nothing_outside() -> None:
    picture = np.zeros((300, 400, 3), np.uint8)
    box = Placement(box=(400, 200, 400, 300), video=(0, 16, 200, 150))  # half density per axis: a quarter
    inside = _reference(slice(250, 450), slice(450, 750))
    half_out = _reference(slice(250, 450), slice(200, 600))  # columns 200-399 lie left of the box
    got_in = content_density(picture, 0, 1, None, {0: box}, _spec(), inside, VALID)
    got_half = content_density(picture, 0, 1, None, {0: box}, _spec(), half_out, VALID)
    assert got_in is not None and abs(got_in - 0.25) < 2e-3, got_in
    assert got_half is not None and abs(got_half - 0.125) < 2e-3, got_half
    assert content_density(picture, 1, 2, None, {0: box}, _spec(), inside, VALID) == 0.0  # an eye with no box
    assert content_density(picture, 0, 1, None, None, _spec(), np.zeros_like(inside), VALID) is None
