"""The fast paper filter against filterpy's KalmanFilter run sample by sample (the oracle), on short real
traces."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from scipy.linalg import block_diag

from predictor import kalman_paper as kp
from predictor.resample import resample_paper
from predictor.traces.loader import load_trace


def _q(dt):
    return block_diag(
        Q_discrete_white_noise(dim=2, dt=dt, var=kp.VAR_Q_POS, block_size=3),
        Q_discrete_white_noise(dim=2, dt=dt, var=kp.VAR_Q_QUAT, block_size=4),
    )


def _f(dt):
    return block_diag(*[np.array([[1.0, dt], [0.0, 1.0]])] * 7)


def oracle(z, dt=kp.DT_S, dts=None):
    """The reference's loop, with filterpy; ``dts`` per sample builds F and Q from each step (online)."""
    kf = KalmanFilter(dim_x=14, dim_z=7)
    kf.F = _f(dt)
    np.put(kf.H, np.arange(0, kf.H.size, kf.dim_x + 2), 1.0)
    kf.R *= kp.VAR_R
    kf.Q = _q(dt)
    z_prev = np.zeros(7)
    out = []
    for i, zz in enumerate(z):
        if all(e == 1 for e in -np.sign(z_prev[3:]) * np.sign(zz[3:])):
            kf.x = np.zeros((14, 1))
            kf.P = np.eye(14)
        if dts is None:
            kf.predict()
        else:
            kf.predict(F=_f(dts[i]), Q=_q(dts[i]))
        kf.update(zz)
        out.append(kf.x[:, 0].copy())
        z_prev = zz
    return np.array(out).reshape(-1, 7, 2)


@pytest.fixture(scope="module")
def trace8(hololens_dir):
    return load_trace(hololens_dir / "8.csv")


def test_filterpy_matches_reference_q_and_f():
    """filterpy 2.0's Q_discrete_white_noise is the 1.4.x block layout the reference relied on."""
    q = Q_discrete_white_noise(dim=2, dt=0.005, var=1e3, block_size=3)
    block = np.array([[0.25 * 0.005**4, 0.5 * 0.005**3], [0.5 * 0.005**3, 0.005**2]]) * 1e3
    np.testing.assert_array_equal(q, block_diag(block, block, block))


def test_fixed_step_equals_filterpy(trace8):
    resampled = resample_paper(trace8)
    z = kp.to_components(resampled.position_m, resampled.orientation_xyzw)[3500:4600]
    resets = np.flatnonzero(kp.sign_flip_resets(z))
    assert len(resets) >= 2, "the slice should contain sign flips (reset path)"
    fast = kp.filter_fixed_step(z)
    ref = oracle(z)
    np.testing.assert_allclose(fast, ref, rtol=1e-9, atol=1e-11)


def test_uneven_equals_filterpy(trace8):
    raw = trace8.slice(1200, 1700)
    z = kp.to_components(raw.position_m, raw.orientation_xyzw)
    dts = np.diff(raw.t_s, prepend=raw.t_s[0])
    fast = kp.filter_uneven(raw.t_s, z)
    np.testing.assert_allclose(fast, oracle(z, dts=dts), rtol=1e-9, atol=1e-11)


@pytest.mark.parametrize("dt_s", [None, 0.005])
def test_online_class_equals_batch(trace8, dt_s):
    raw = trace8.slice(0, 800)
    if dt_s is not None:
        raw = resample_paper(trace8).slice(3500, 4300)
    batch_pos, batch_q = kp.KalmanPaperPredictor(dt_s=dt_s).predict_trace(raw, 0.06)
    online = kp.KalmanPaperPredictor(dt_s=dt_s)
    for k in range(len(raw)):
        online.update(raw.t_s[k], raw.position_m[k], raw.orientation_xyzw[k])
        pose = online.predict(raw.t_s[k] + 0.06)
        np.testing.assert_allclose(pose.position_m, batch_pos[k], rtol=1e-9, atol=1e-12)
        q = batch_q[k] / np.linalg.norm(batch_q[k])
        np.testing.assert_allclose(pose.orientation_xyzw, q, rtol=1e-9, atol=1e-12)
        assert np.linalg.norm(pose.orientation_xyzw) == pytest.approx(1.0)


def test_affine_scan_matches_loop():
    rng = np.random.default_rng(3)
    a = rng.uniform(-0.6, 0.6, (1000, 2, 2))
    a[[10, 500]] = 0.0
    b = rng.normal(size=(1000, 2, 3))
    s = np.zeros((2, 3))
    ref = []
    for k in range(1000):
        s = a[k] @ s + b[k]
        ref.append(s)
    np.testing.assert_allclose(kp.affine_scan(a, b), np.array(ref), rtol=1e-10, atol=1e-12)
