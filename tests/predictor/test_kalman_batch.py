"""The batch filter (predictor/kalman_batch.py) is ``KalmanPredictor`` (predictor/kalman.py), step for step: the
states after every sample and the predictions at every LAT, for several candidates run together, on real HoloLens
and Quest Pro recordings and on a synthetic trace with a gap, a position jump, an orientation jump and sign flips."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from predictor.kalman import AxisModel, KalmanParams, KalmanPredictor
from predictor.kalman_batch import BatchFilter, FilterCandidate, batch_predictions
from predictor.noise_adaptation import NoiseAdaptation
from predictor.quaternion import exp_rotvec, normalise, rotate
from predictor.traces.loader import load_trace
from predictor.traces.types import Trace

LATS_S = (0.02, 0.06, 0.1)
#: the defaults, the filter without adaptation, and two others that differ in every group, adaptation and lever
CANDIDATES = [
    KalmanParams(),
    KalmanParams(pos_noise=None, rot_noise=None),
    KalmanParams(
        pos_horizontal=AxisModel(0.7, 0.1, 3.0, 2e-3, 1.0, 100.0),
        rot_vertical=AxisModel(float("inf"), 0.01, 1e5, 3e-4, 10.0, 1000.0),
        pos_noise=NoiseAdaptation(0.1, 0.2, window_s=1.0, rate_per_s=3.0),
        rot_noise=NoiseAdaptation(-0.3, 0.0, window_s=0.25, rate_per_s=10.0, min_factor=0.5),
        pivot_to_device_m=(0.0, 0.0, 0.12),
    ),
    KalmanParams(
        rot_horizontal=AxisModel(0.3, 0.0025, 1e6, 1e-3, 10.0, 1000.0),
        pos_vertical=AxisModel(0.5, 0.02, 100.0, 5e-4, 1.0, 100.0),
        rot_noise=None,
        pivot_to_device_m=(0.0, -0.03, 0.0),
    ),
]
#: floating-point agreement: the same operations in the same order, up to numpy's vectorised arithmetic
ATOL = 1e-12


def synthetic() -> Trace:
    """60 Hz with jittered steps: a turning, walking head, a 0.4 s gap, a 0.8 m relocalisation, a 40 deg
    orientation jump, and every other quaternion's sign flipped (the HoloLens does that)."""
    rng = np.random.default_rng(7)
    t = np.cumsum(rng.uniform(0.012, 0.022, 700))
    t[300:] += 0.4  # a gap longer than gap_reset_s
    pos = np.column_stack([0.3 * np.sin(t), 0.02 * np.sin(9 * t), 0.5 * t]) + rng.normal(0, 1e-3, (700, 3))
    pos[450:] += (0.8, 0.0, 0.0)  # a relocalisation: a position innovation over jump_m
    rv = np.column_stack([0.2 * np.sin(3 * t), 1.5 * np.sin(0.7 * t), 0.1 * np.cos(2 * t)])
    rv[550:, 1] += np.radians(40)  # an orientation innovation over jump_rad
    q = exp_rotvec(rv + rng.normal(0, 2e-4, rv.shape))
    q[::2] *= -1.0
    return Trace("synthetic", t, pos, q)


@pytest.fixture(scope="module")
def cases(hololens_dir, eyenavgs_dir):
    """Per trace: the trace and, per candidate, KalmanPredictor's states and predictions on it."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # short last lines, lone last eye rows
        holo = load_trace(hololens_dir / "8.csv")  # a 2.8 m relocalisation at 27.9 s
        quest = load_trace(eyenavgs_dir / "berlin" / "user101_berlin.csv")
    out = []
    for trace in (holo.slice(1200, 1900), quest.slice(0, 700), synthetic()):
        refs = []
        for params in CANDIDATES:
            kp = KalmanPredictor(params)
            refs.append((kp.filter_states(trace), kp.predict_trace_lats(trace, LATS_S)))
        out.append((trace, refs))
    return out


@pytest.mark.parametrize("which", [0, 1, 2])
def test_states_after_every_sample_equal_kalman_predictor(cases, which):
    trace, refs = cases[which]
    limits = CANDIDATES[0]
    # orientation: one batch of every candidate's orientation filter
    xs, qs = BatchFilter([FilterCandidate.of(p, True) for p in CANDIDATES], limits, True).run(
        trace.t_s, trace.orientation_xyzw
    )
    for b, (ref, _) in enumerate(refs):
        np.testing.assert_allclose(qs[:, b], ref["q_xyzw"], rtol=0, atol=ATOL, err_msg=f"candidate {b}: q")
        np.testing.assert_allclose(xs[:, b, :, 1], ref["w"], rtol=0, atol=1e-9, err_msg=f"candidate {b}: w")
        np.testing.assert_allclose(xs[:, b, :, 2], ref["alpha"], rtol=1e-9, atol=1e-7, err_msg=f"candidate {b}")
    # position: each candidate tracks the pivot of its own lever
    q_meas = normalise(trace.orientation_xyzw)
    z = np.stack([trace.position_m - rotate(q_meas, np.array(p.pivot_to_device_m)) for p in CANDIDATES], axis=1)
    xs, _ = BatchFilter([FilterCandidate.of(p, False) for p in CANDIDATES], limits, False).run(trace.t_s, z)
    for b, (ref, _) in enumerate(refs):
        for i, name in enumerate(("pos", "vel", "acc")):
            scale = np.abs(ref[name]).max()
            np.testing.assert_allclose(xs[:, b, :, i], ref[name], rtol=0, atol=ATOL * max(1.0, scale), err_msg=name)


@pytest.mark.parametrize("which", [0, 1, 2])
def test_predictions_equal_kalman_predictor(cases, which):
    trace, refs = cases[which]
    # every candidate in one batch (they share the limits), and the last one alone with its own orientations
    runs = [(CANDIDATES, range(len(CANDIDATES))), (CANDIDATES[-1:], [len(CANDIDATES) - 1])]
    for cands, index in runs:
        params = cands[-1]
        rot = batch_predictions([FilterCandidate.of(p, True) for p in cands], trace, params, True, LATS_S)
        q_pred = [[ref[j][1] for ref in (refs[b][1] for b in index)] for j in range(len(LATS_S))]
        for col, b in enumerate(index):
            pos = batch_predictions(
                [FilterCandidate.of(p, False) for p in cands],
                trace,
                params,
                False,
                LATS_S,
                levers_m=[p.pivot_to_device_m for p in cands],
                q_pred=[q_pred[j][col] for j in range(len(LATS_S))],
            )
            for j in range(len(LATS_S)):
                ref = refs[b][1][j]
                np.testing.assert_allclose(rot[j][:, col], ref[1], rtol=0, atol=ATOL, err_msg=f"{b} LAT {j}")
                np.testing.assert_allclose(pos[j][:, col], ref[0], rtol=0, atol=ATOL, err_msg=f"{b} LAT {j}")


def test_the_synthetic_trace_meets_every_branch():
    """The gap and the two jumps are there (so the equality above covers them); an extreme adaptation (fast, with
    a low ceiling) still matches."""
    trace = synthetic()
    params = KalmanParams()
    assert np.diff(trace.t_s).max() > params.gap_reset_s
    assert np.linalg.norm(np.diff(trace.position_m, axis=0), axis=1).max() > params.jump_m
    flips = np.sum(trace.orientation_xyzw[1:] * trace.orientation_xyzw[:-1], axis=1) < 0
    assert flips.mean() > 0.9
    wild = replace(params, rot_noise=NoiseAdaptation(0.9, 0.9, window_s=0.05, rate_per_s=200.0, max_factor=2.0))
    got = batch_predictions([FilterCandidate.of(wild, True)], trace, wild, True, LATS_S)
    ref = KalmanPredictor(wild).predict_trace_lats(trace, LATS_S)
    for j in range(len(LATS_S)):
        np.testing.assert_allclose(got[j][:, 0], ref[j][1], rtol=0, atol=ATOL)
