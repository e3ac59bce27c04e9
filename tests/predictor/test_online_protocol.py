"""The online protocol: raw samples one by one, ground truth interpolated at t_k + LAT, gaps skipped and
counted, and no prediction depends on any later sample."""

from __future__ import annotations

import numpy as np
import pytest

from predictor.autoreg import AutoRegPredictor, fit_autoreg
from predictor.baseline import BaselinePredictor
from predictor.evaluation.evaluate import evaluate, online_targets
from predictor.kalman_paper import KalmanPaperPredictor
from predictor.resample import resample_paper
from predictor.traces.loader import load_trace
from predictor.traces.sampling import find_gaps, interpolate
from predictor.traces.types import Trace


@pytest.fixture(scope="module")
def raw8(hololens_dir):
    return load_trace(hololens_dir / "8.csv")


@pytest.fixture(scope="module")
def autoreg_model(hololens_dir):
    return fit_autoreg(resample_paper(load_trace(hololens_dir / "3.csv")))


def _predictors(model):
    return {
        "baseline": BaselinePredictor(),
        "kalman-paper": KalmanPaperPredictor(),
        "autoreg": AutoRegPredictor(model),
    }


@pytest.mark.parametrize("name", ["baseline", "kalman-paper", "autoreg"])
def test_no_future_sample_changes_a_prediction(raw8, autoreg_model, name):
    trace = raw8.slice(0, 900)
    k = 600
    rng = np.random.default_rng(7)
    changed = trace.slice(0)
    changed.position_m[k + 1 :] += rng.normal(0, 0.2, changed.position_m[k + 1 :].shape)
    changed.orientation_xyzw[k + 1 :] *= -1.0  # a sign flip, and new rotations
    changed.orientation_xyzw[k + 1 :] = np.roll(changed.orientation_xyzw[k + 1 :], 1, axis=1)
    changed.t_s[k + 1 :] += 0.05  # and later times
    pred = _predictors(autoreg_model)[name]
    before = pred.predict_trace(trace, 0.06)
    after = pred.predict_trace(changed, 0.06)
    for a, b in zip(before, after, strict=True):
        np.testing.assert_array_equal(a[: k + 1], b[: k + 1])
        assert not np.allclose(a[k + 1 :], b[k + 1 :])


def test_targets_in_gaps_are_skipped_and_counted_targets_past_end_not_scored():
    t = np.array([0.0, 0.016, 0.032, 0.048, 0.3, 0.316, 0.332])  # a 252 ms gap after 0.048
    trace = Trace("gap", t, np.zeros((7, 3)), np.tile([0, 0, 0, 1.0], (7, 1)))
    scored, target, skipped = online_targets(trace, 0.06)
    # targets: 0.06 0.076 0.092 0.108 (in the gap) | 0.36 0.376 0.392 (past the end)
    assert skipped == 4
    assert scored.tolist() == [False] * 7
    scored, _, skipped = online_targets(trace, 0.016)
    assert skipped == 1  # 0.064 from 0.048
    assert scored.tolist() == [True, True, True, False, True, True, False]
    scored, _, skipped = online_targets(trace, 0.252)  # from 0.048 exactly onto the sample after the gap
    assert skipped == 3 and scored[3]


def test_online_scores_against_interpolated_ground_truth(raw8):
    trace = raw8.slice(0, 500)
    result = evaluate([trace], ["baseline"], [60], protocol="online", progress=False)
    (errors,) = result.errors
    scored, target, skipped = online_targets(trace, 0.06)
    true_pos, _ = interpolate(trace, target[scored])
    expected = np.linalg.norm(true_pos - trace.position_m[scored], axis=1)
    np.testing.assert_allclose(errors.pos_err_m, expected)
    assert errors.skipped == skipped
    assert result.prepared["8"] is trace  # the raw samples, not resampled


def test_online_kalman_paper_uses_actual_time_steps(raw8):
    trace = raw8.slice(0, 400)
    result = evaluate([trace], ["kalman-paper"], [40], protocol="online", progress=False)
    pos, quat = KalmanPaperPredictor(dt_s=None).predict_trace(trace, 0.04)
    fixed, _ = KalmanPaperPredictor(dt_s=0.005).predict_trace(trace, 0.04)
    scored, target, _ = online_targets(trace, 0.04)
    true_pos, _ = interpolate(trace, target[scored])
    np.testing.assert_allclose(result.errors[0].pos_err_m, np.linalg.norm(true_pos - pos[scored], axis=1))
    assert not np.allclose(pos, fixed)


def test_gap_long_enough_skips_in_full_run(hololens_dir):
    trace = load_trace(hololens_dir / "8.csv")
    result = evaluate([trace], ["baseline"], [100], protocol="online", progress=False)
    gaps = find_gaps(trace, 0.1)
    assert max(b - a for a, b in gaps) == pytest.approx(0.6033682)
    # the predictions made in the last 100 ms before each gap aim into it
    expected = sum(int(np.count_nonzero((trace.t_s + 0.1 > a) & (trace.t_s + 0.1 < b))) for a, b in gaps)
    assert result.errors[0].skipped == expected >= 5
