"""Issue 14's targets for ``kalman`` on the 33 real EyeNavGS recordings (Meta Quest Pro, about 72 Hz, users 101-111
in three scenes; ../shared/traces/eyenavgs), online protocol, geodesic angle, scored by
predictor.evaluation.evaluate (the same code as ``vvcast eval``). The HoloLens targets are in test_kalman_targets.py."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from predictor.evaluation.evaluate import evaluate

LATS_MS = [20, 40, 60, 80, 100]
METHODS = ["baseline", "cv", "kalman"]


@pytest.fixture(scope="module")
def rows(eyenavgs_dir):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the two recordings that end with a lone left eye row
        res = evaluate([eyenavgs_dir], METHODS, LATS_MS, protocol="online", progress=False)
    assert len(res.traces) == 33
    return {(r["method"], r["trace"], r["lat_ms"]): r for r in res.rows}


def mean(rows, method: str, lat: int, col: str) -> float:
    return float(np.mean([r[col] for (m, _, la), r in rows.items() if m == method and la == lat]))


def test_at_60ms_angle_and_position_well_ahead_of_cv(rows):
    assert mean(rows, "kalman", 60, "mae_ang_deg") <= 0.95 * mean(rows, "cv", 60, "mae_ang_deg")
    assert mean(rows, "kalman", 60, "mae_pos_m") <= 0.90 * mean(rows, "cv", 60, "mae_pos_m")


@pytest.mark.parametrize("lat", [20, 100])
def test_at_20_and_100ms_no_worse_than_cv(rows, lat):
    for col in ("mae_ang_deg", "mae_pos_m"):
        assert mean(rows, "kalman", lat, col) <= mean(rows, "cv", lat, col), col


def test_at_60ms_no_recording_worse_than_cv_by_more_than_3_percent_in_angle(rows):
    worst = max(
        r["mae_ang_deg"] / rows[("cv", trace, 60)]["mae_ang_deg"]
        for (m, trace, lat), r in rows.items()
        if m == "kalman" and lat == 60
    )
    assert worst <= 1.03


def test_no_more_large_errors_than_baseline(rows):
    """berlin/user110 loses tracking and jumps 157 deg in one frame (docs/traces.md): every method has a few errors
    over 45 deg there; kalman has no more than baseline, and none larger."""
    for lat in LATS_MS:
        mine = [r for (m, _, la), r in rows.items() if m == "kalman" and la == lat]
        base = [r for (m, _, la), r in rows.items() if m == "baseline" and la == lat]
        assert sum(r["n_gt45"] for r in mine) <= sum(r["n_gt45"] for r in base), lat
        assert max(r["max_ang_deg"] for r in mine) <= max(r["max_ang_deg"] for r in base), lat


def test_never_worse_than_baseline_on_any_recording_at_any_lat(rows):
    for (method, trace, lat), r in rows.items():
        if method == "kalman":
            base = rows[("baseline", trace, lat)]
            assert r["mae_pos_m"] < base["mae_pos_m"] and r["mae_ang_deg"] < base["mae_ang_deg"], (trace, lat)
