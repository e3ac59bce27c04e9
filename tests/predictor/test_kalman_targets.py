"""The targets for ``kalman`` on the real HoloLens traces 1-10 (../shared), both protocols, LAT 20-100 ms, geodesic
angle, scored by predictor.evaluation.evaluate (the same code as ``vvcast eval``): issue 7's that are met, and issue
14's for the HoloLens (tests/predictor/test_kalman_targets_quest.py has the Quest Pro's and the cross-headset check).

Issue 7's two angle targets (0.85x cv online, 0.80x kalman-paper resampled, at 60 ms) were withdrawn by issue 14:
the best causal predictors measured stop near 0.86x / 0.84x (no linear predictor of the orientation from its own
history gets closer: benchmarks/tune_kalman.py --linear-bound; nor does a linear correction from orientation and
position history: benchmarks/fit_head_frame_linear.py; docs/predictors.md). What the filter meets is asserted
instead."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from predictor.evaluation.evaluate import evaluate

LATS_MS = [20, 40, 60, 80, 100]
METHODS = ["baseline", "cv", "kalman-paper", "kalman"]


@pytest.fixture(scope="module")
def results(hololens_dir):
    paths = [hololens_dir / f"{i}.csv" for i in range(1, 11)]
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the short last lines of the recordings
        for protocol in ("online", "resampled"):
            res = evaluate(paths, METHODS, LATS_MS, protocol=protocol, progress=False)
            out[protocol] = {(r["method"], r["trace"], r["lat_ms"]): r for r in res.rows}
    return out


def mean(results, protocol: str, method: str, lat: int, col: str) -> float:
    return float(np.mean([r[col] for (m, _, la), r in results[protocol].items() if m == method and la == lat]))


@pytest.mark.parametrize("protocol", ["online", "resampled"])
def test_never_worse_than_baseline_on_any_trace_at_any_lat(results, protocol):
    rows = results[protocol]
    for (method, trace, lat), r in rows.items():
        if method != "kalman":
            continue
        base = rows[("baseline", trace, lat)]
        assert r["mae_pos_m"] < base["mae_pos_m"], (protocol, trace, lat)
        assert r["mae_ang_deg"] < base["mae_ang_deg"], (protocol, trace, lat)


@pytest.mark.parametrize("protocol", ["online", "resampled"])
def test_no_more_large_errors_than_baseline(results, protocol):
    for lat in LATS_MS:
        rows = [(t, r) for (m, t, la), r in results[protocol].items() if m == "kalman" and la == lat]
        base = {t: r for (m, t, la), r in results[protocol].items() if m == "baseline" and la == lat}
        assert sum(r["n_gt45"] for _, r in rows) <= sum(b["n_gt45"] for b in base.values()), (protocol, lat)
        assert max(r["max_ang_deg"] for _, r in rows) <= max(b["max_ang_deg"] for b in base.values()), (protocol, lat)
        if lat <= 60:
            assert all(r["n_gt45"] == 0 for _, r in rows), (protocol, lat)


def test_beats_cv_online_and_kalman_paper_resampled_at_every_lat(results):
    for lat in LATS_MS:
        for col in ("mae_pos_m", "mae_ang_deg"):
            assert mean(results, "online", "kalman", lat, col) < mean(results, "online", "cv", lat, col), (lat, col)
            assert mean(results, "resampled", "kalman", lat, col) < mean(
                results, "resampled", "kalman-paper", lat, col
            ), (lat, col)


def test_position_target_online_at_60ms(results):
    assert mean(results, "online", "kalman", 60, "mae_pos_m") <= 0.85 * mean(results, "online", "cv", 60, "mae_pos_m")


def test_position_target_resampled_at_60ms(results):
    k = mean(results, "resampled", "kalman", 60, "mae_pos_m")
    assert k <= 0.80 * mean(results, "resampled", "kalman-paper", 60, "mae_pos_m")


def test_angle_online_at_60ms_hololens_no_worse_than_before(results):
    """Issue 14's HoloLens target (the issue-7 target of 0.85x cv is withdrawn: the best causal predictors measured
    stop near 0.86x, README): no worse than the previous default's 0.929x."""
    k = mean(results, "online", "kalman", 60, "mae_ang_deg")
    assert k <= 0.93 * mean(results, "online", "cv", 60, "mae_ang_deg")


def test_angle_resampled_at_60ms_what_is_met(results):
    """The issue-7 target of 0.80x kalman-paper resampled is withdrawn (the best causal predictor measured stops at
    0.844x, README); what the filter meets, 0.895x, is held."""
    k = mean(results, "resampled", "kalman", 60, "mae_ang_deg")
    assert k <= 0.90 * mean(results, "resampled", "kalman-paper", 60, "mae_ang_deg")
