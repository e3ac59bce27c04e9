"""The seen-picture score of one eye: the shown picture against the reference drawn at the true pose
(docs/replay.md, "Seen-picture score").

Pictures are (H, W, 3) float32 RGB in 0..1, as the display emits them over black (AR: the passthrough is not part of
the picture; VR: the background colour composited in by both sides). ``valid`` (H, W) bool marks the pixels that
count: False on the frame tag's pixels, which are left out of every metric.

- FLIP: NVIDIA's reference implementation (``flip_evaluator``), LDR, pixels per degree from the eye's projection at
  its centre; its mean over the valid pixels (the tag's pixels are given the reference's values first, so FLIP's
  spatial filters see no tag either).
- PSNR-Y: scikit-image's ``peak_signal_noise_ratio`` on the BT.601 luma of the pixels where either picture shows
  content (the union of the content masks), capped at PSNR_CAP_DB for equal pictures (JSON has no infinity).
- holes: the share of the reference's content pixels that the shown picture leaves empty.
- registration: the shift (px) that best aligns the shown content mask with the reference's
  (``skimage.registration.phase_cross_correlation``, to a tenth of a pixel), its length; both masks are taken
  where the shown frame's quad covers the eye (``coverage``), so that content the frame never had (a border that
  reprojection uncovered: a hole) does not pull the alignment.

A pixel shows content when its largest channel exceeds CONTENT_MIN: the renderer clears to black, and the web client
keys black away (client_web/js/xr_renderer.js ``u_key_black``, fully transparent below 0.03).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: a pixel whose largest channel (0..1) is above this shows content (between the client's key edges 0.03..0.10)
CONTENT_MIN = 0.05
#: PSNR of two equal pictures (dB): the metric's infinity, written as a number
PSNR_CAP_DB = 100.0
#: BT.601 luma weights (R, G, B): the codecs' Y
LUMA_601 = np.array([0.299, 0.587, 0.114], dtype=np.float32)
#: the registration's precision: 1 / this of a pixel
REGISTRATION_UPSAMPLE = 10


@dataclass(frozen=True)
class EyeScore:
    """One eye of one displayed frame. ``None`` where a metric has nothing to measure (no content in either
    picture, or FLIP not asked for)."""

    flip_mean: float | None
    psnr_db: float | None
    holes_share: float | None  # 0..1 of the reference's content pixels
    reg_px: float | None  # length of the aligning shift, px
    reg_shift_px: tuple[float, float] | None  # (dy, dx): the shown content sits this far from the reference's
    content_px: int  # the reference's content pixels counted (valid ones)


def content_mask(rgb: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels whose largest channel is above CONTENT_MIN."""
    return np.asarray(rgb).max(axis=2) > CONTENT_MIN


def pixels_per_degree(projection: np.ndarray, height_px: int) -> float:
    """Pixels per degree at the centre of an eye of ``height_px`` rows with this (4, 4) OpenGL projection: the
    vertical focal length in pixels times pi / 180."""
    focal_px = abs(float(np.asarray(projection)[1, 1])) * height_px / 2.0
    return focal_px * math.pi / 180.0


def _check(reference: np.ndarray, shown: np.ndarray, valid: np.ndarray) -> None:
    if reference.shape != shown.shape or reference.ndim != 3 or reference.shape[2] != 3:
        raise ValueError(f"pictures must be two (H, W, 3) arrays of one size, got {reference.shape}, {shown.shape}")
    if valid.shape != reference.shape[:2]:
        raise ValueError(f"valid mask {valid.shape} does not match the pictures {reference.shape[:2]}")


def flip_margin_px(ppd: float) -> int:
    """How far (px) FLIP's error at a pixel can reach from where the two pictures differ: LDR-FLIP filters each
    picture once, with its colour (CSF) filter of radius ceil(3 sqrt(0.04 / (2 pi^2)) ppd) and its feature
    detectors of radius ceil(3 * 0.5 * 0.082 ppd), then compares them pixel by pixel, with no global normalisation. A
    pixel farther than one radius from every difference sees equal filtered values (error exactly 0), and one
    within it sees only pixels within two radii: twice the larger radius, plus a guard."""
    spatial = math.ceil(3.0 * math.sqrt(0.04 / (2.0 * math.pi**2)) * ppd)
    feature = math.ceil(3.0 * 0.5 * 0.082 * ppd)
    return 2 * max(spatial, feature) + 4


def difference_box(reference: np.ndarray, test: np.ndarray, margin_px: int) -> tuple[int, int, int, int] | None:
    """(top, bottom, left, right), exclusive ends: the box around every pixel where the pictures differ, grown by
    ``margin_px`` and clipped to the picture; None when they are equal."""
    differs = np.any(reference != test, axis=2)
    rows = np.flatnonzero(differs.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(differs.any(axis=0))
    h, w = differs.shape
    return (
        max(0, int(rows[0]) - margin_px),
        min(h, int(rows[-1]) + 1 + margin_px),
        max(0, int(cols[0]) - margin_px),
        min(w, int(cols[-1]) + 1 + margin_px),
    )


def flip_map(reference: np.ndarray, shown: np.ndarray, valid: np.ndarray, ppd: float) -> np.ndarray:
    """FLIP's (H, W) float32 error map (0..1) of ``shown`` against ``reference``; the invalid pixels are 0.

    FLIP runs on the box where the pictures differ grown by :func:`flip_margin_px`; outside it the map is exactly 0,
    as FLIP over the whole eye gives there (tests/headset/test_score_metrics.py checks the two equal). A figure
    covers a small part of a headset's eye, so this is most of FLIP's cost saved on the same full-size pictures."""
    import flip_evaluator

    _check(reference, shown, valid)
    test = np.where(valid[..., None], shown, reference).astype(np.float32)
    ref = np.asarray(reference, dtype=np.float32)
    out = np.zeros(valid.shape, dtype=np.float32)
    box = difference_box(ref, test, flip_margin_px(ppd))
    if box is None:
        return out
    top, bottom, left, right = box
    error, _, _ = flip_evaluator.evaluate(
        np.ascontiguousarray(ref[top:bottom, left:right]),
        np.ascontiguousarray(test[top:bottom, left:right]),
        "LDR",
        applyMagma=False,
        computeMeanError=False,
        parameters={"ppd": float(ppd)},
    )
    out[top:bottom, left:right] = np.asarray(error, dtype=np.float32).reshape(bottom - top, right - left)
    return np.where(valid, out, 0.0).astype(np.float32)


def flip_mean(error_map: np.ndarray, valid: np.ndarray) -> float | None:
    """The mean of a FLIP map over the valid pixels (None when there are none)."""
    n = int(valid.sum())
    return float(error_map[valid].mean()) if n else None


def psnr_y(reference: np.ndarray, shown: np.ndarray, mask: np.ndarray) -> float | None:
    """PSNR (dB) of the BT.601 luma over the ``mask`` pixels, data range 1; PSNR_CAP_DB when they are equal, None
    when the mask is empty."""
    from skimage.metrics import peak_signal_noise_ratio

    if not mask.any():
        return None
    ref_y = reference[mask] @ LUMA_601
    shown_y = shown[mask] @ LUMA_601
    if np.array_equal(ref_y, shown_y):
        return PSNR_CAP_DB
    return min(float(peak_signal_noise_ratio(ref_y, shown_y, data_range=1.0)), PSNR_CAP_DB)


def holes_share(reference_content: np.ndarray, shown_content: np.ndarray, valid: np.ndarray) -> float | None:
    """The share (0..1) of the reference's valid content pixels where the shown picture has none (None: the
    reference shows no content)."""
    wanted = reference_content & valid
    n = int(wanted.sum())
    return float((wanted & ~shown_content).sum() / n) if n else None


def registration_shift(
    reference_content: np.ndarray, shown_content: np.ndarray, valid: np.ndarray
) -> tuple[float, float] | None:
    """(dy, dx) px: how far the shown content mask sits from the reference's (the shift that, applied to the
    reference's mask, best aligns it with the shown one); None when either has no content."""
    from skimage.registration import phase_cross_correlation

    ref = (reference_content & valid).astype(np.float32)
    shown = (shown_content & valid).astype(np.float32)
    if not ref.any() or not shown.any():
        return None
    shift, _, _ = phase_cross_correlation(shown, ref, upsample_factor=REGISTRATION_UPSAMPLE, normalization=None)
    return float(shift[0]), float(shift[1])


def score_eye(
    reference: np.ndarray, shown: np.ndarray, valid: np.ndarray, ppd: float | None, coverage: np.ndarray | None = None
) -> tuple[EyeScore, np.ndarray | None]:
    """Every metric of one eye, and FLIP's error map (None when ``ppd`` is None: FLIP not asked for).
    ``coverage``: (H, W) bool, where the shown frame's quad covers the eye (None: everywhere)."""
    _check(reference, shown, valid)
    ref_content = content_mask(reference)
    shown_content = content_mask(shown)
    union = (ref_content | shown_content) & valid
    error = flip_map(reference, shown, valid, ppd) if ppd is not None else None
    shift = registration_shift(ref_content, shown_content, valid if coverage is None else valid & coverage)
    score = EyeScore(
        flip_mean=flip_mean(error, valid) if error is not None else None,
        psnr_db=psnr_y(reference, shown, union),
        holes_share=holes_share(ref_content, shown_content, valid),
        reg_px=None if shift is None else math.hypot(*shift),
        reg_shift_px=shift,
        content_px=int((ref_content & valid).sum()),
    )
    return score, error
