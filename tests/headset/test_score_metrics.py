"""The seen-picture score's metrics (headset.score.metrics), each with a known answer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from headset.score import metrics as m
from server.render.view import perspective

H, W = 120, 160


def _content(shift: tuple[int, int] = (0, 0)) -> np.ndarray:
    """A textured blob on black: content in a 50 x 70 box at (30, 40) + shift, colours from a fixed seed."""
    rng = np.random.default_rng(7)
    texture = 0.3 + 0.6 * rng.random((50, 70, 3))
    out = np.zeros((H, W, 3), np.float32)
    y, x = 30 + shift[0], 40 + shift[1]
    out[y : y + 50, x : x + 70] = texture
    return out


def _valid() -> np.ndarray:
    return np.ones((H, W), bool)


def test_the_same_picture_scores_flip_0_psnr_capped_no_hole_no_shift() -> None:
    ref = _content()
    score, error = m.score_eye(ref, ref.copy(), _valid(), ppd=20.0)
    assert error is not None and float(error.max()) == 0.0
    assert score.flip_mean == 0.0
    assert score.psnr_db == m.PSNR_CAP_DB
    assert score.holes_share == 0.0
    assert score.reg_px == pytest.approx(0.0, abs=1e-6)
    assert score.content_px == 50 * 70


def test_a_shifted_picture_gives_the_shift_in_pixels() -> None:
    ref = _content()
    shown = _content(shift=(3, -5))
    score, _ = m.score_eye(ref, shown, _valid(), ppd=None)
    assert score.reg_shift_px == pytest.approx((3.0, -5.0), abs=0.15)
    assert score.reg_px == pytest.approx(math.hypot(3, 5), abs=0.15)
    assert score.flip_mean is None  # FLIP not asked for


def test_a_hole_gives_its_share_of_the_content() -> None:
    ref = _content()
    shown = ref.copy()
    shown[30:40, 40:110] = 0.0  # 10 of the blob's 50 rows gone: a border left empty by reprojection
    score, _ = m.score_eye(ref, shown, _valid(), ppd=None)
    assert score.holes_share == pytest.approx(10 / 50)


def test_psnr_y_of_a_known_luma_error() -> None:
    ref = _content()
    shown = ref + 0.01  # every channel +0.01: luma +0.01 (the weights sum to 1)
    mask = m.content_mask(ref)
    assert m.psnr_y(ref, shown, mask) == pytest.approx(40.0, abs=1e-3)  # 20 log10(1 / 0.01)


def test_psnr_counts_the_union_of_both_pictures_content() -> None:
    ref = _content()
    shown = _content(shift=(0, 10))
    score, _ = m.score_eye(ref, shown, _valid(), ppd=None)
    union = m.content_mask(ref) | m.content_mask(shown)
    assert union.sum() == 50 * 80
    assert score.psnr_db == pytest.approx(m.psnr_y(ref, shown, union))


def test_the_tags_pixels_count_nowhere() -> None:
    ref = _content()
    shown = ref.copy()
    valid = _valid()
    shown[:8, :] = 1.0  # the tag's strip, drawn white here: outside every metric
    valid[:8, :] = False
    score, error = m.score_eye(ref, shown, valid, ppd=20.0)
    assert score.flip_mean == 0.0 and error is not None and float(error.max()) == 0.0
    assert score.psnr_db == m.PSNR_CAP_DB
    assert score.reg_px == pytest.approx(0.0, abs=1e-6)


def test_flip_grows_with_the_error() -> None:
    ref = _content()
    rng = np.random.default_rng(1)
    small = np.clip(ref + 0.02 * rng.standard_normal(ref.shape), 0, 1).astype(np.float32)
    large = np.clip(ref + 0.2 * rng.standard_normal(ref.shape), 0, 1).astype(np.float32)
    s_small, _ = m.score_eye(ref, small, _valid(), ppd=20.0)
    s_large, _ = m.score_eye(ref, large, _valid(), ppd=20.0)
    assert 0.0 < s_small.flip_mean < s_large.flip_mean <= 1.0


def test_pixels_per_degree_from_the_projection() -> None:
    proj = perspective(60.0, 1440 / 936)
    focal_px = 468 / math.tan(math.radians(30))
    assert m.pixels_per_degree(proj, 936) == pytest.approx(focal_px * math.pi / 180)


def test_nothing_to_measure_is_none_not_zero() -> None:
    black = np.zeros((H, W, 3), np.float32)
    score, _ = m.score_eye(black, black, _valid(), ppd=None)
    assert (score.psnr_db, score.holes_share, score.reg_px) == (None, None, None)


def test_pictures_of_different_sizes_are_refused() -> None:
    with pytest.raises(ValueError, match="one size"):
        m.score_eye(_content(), np.zeros((H, W + 2, 3), np.float32), _valid(), ppd=None)


@pytest.mark.parametrize("ppd", [17.0, 31.5, 60.0])
def test_flip_on_the_difference_box_equals_flip_over_the_whole_eye(ppd: float) -> None:
    """flip_map runs FLIP only around the pixels that differ; the map must be FLIP's own over the whole picture,
    bit for bit (a margin too small for FLIP's filters would change the pixels near the box's edge)."""
    import flip_evaluator

    h, w = 360, 480
    rng = np.random.default_rng(3)
    reference = np.zeros((h, w, 3), np.float32)
    reference[120:220, 200:290] = rng.random((100, 90, 3))
    shown = np.roll(reference, (3, -5), axis=(0, 1)).copy()
    shown[150:160, 230:250] = 0.2  # a blemish inside the figure
    valid = np.ones((h, w), bool)
    valid[:8, :64] = False  # a frame tag's pixels
    box = m.difference_box(reference, np.where(valid[..., None], shown, reference), m.flip_margin_px(ppd))
    assert box is not None and (box[1] - box[0]) * (box[3] - box[2]) < h * w  # the box saves work here
    cropped = m.flip_map(reference, shown, valid, ppd)
    test = np.where(valid[..., None], shown, reference).astype(np.float32)
    whole, _, _ = flip_evaluator.evaluate(
        reference, test, "LDR", applyMagma=False, computeMeanError=False, parameters={"ppd": ppd}
    )
    whole = np.where(valid, np.asarray(whole, np.float32).reshape(h, w), 0.0)
    assert float(np.abs(cropped - whole).max()) == 0.0
    assert float(whole.max()) > 0.1  # the pictures do differ


def test_flip_margin_shrunk_changes_the_map() -> None:
    """The margin is what makes the box exact: half of it leaves a different map near the box's edge (so the
    equality test above can fail)."""
    import flip_evaluator

    ppd = 31.5
    h, w = 200, 200
    reference = np.zeros((h, w, 3), np.float32)
    reference[90:110, 90:110] = 0.9
    shown = reference.copy()
    shown[95:105, 95:105] = 0.1
    top, bottom, left, right = m.difference_box(reference, shown, m.flip_margin_px(ppd) // 4)  # type: ignore[misc]
    small, _, _ = flip_evaluator.evaluate(
        np.ascontiguousarray(reference[top:bottom, left:right]),
        np.ascontiguousarray(shown[top:bottom, left:right]),
        "LDR",
        applyMagma=False,
        computeMeanError=False,
        parameters={"ppd": ppd},
    )
    whole = m.flip_map(reference, shown, np.ones((h, w), bool), ppd)[top:bottom, left:right]
    assert float(np.abs(np.asarray(small).reshape(whole.shape) - whole).max()) > 1e-4
