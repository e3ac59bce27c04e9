"""Angle metrics against pyquaternion (the paper's own metric) and the geodesic angle's properties."""

from __future__ import annotations

import numpy as np
import pytest
from pyquaternion import Quaternion

from predictor.evaluation.metrics import angle_error_deg, summarise
from predictor.quaternion import geodesic_angle_rad, multiply, normalise, paper_angle_rad, rotate, sign_continuous


def _random_unit(rng, n):
    return normalise(rng.normal(size=(n, 4)))


def test_paper_metric_equals_pyquaternion_distance():
    rng = np.random.default_rng(1)
    q = _random_unit(rng, 200)
    q_hat = q + rng.normal(0, 0.05, q.shape)  # unnormalised, as the paper's filter outputs
    q_hat[:20] *= -1  # sign flips score about 180 degrees there
    ours = paper_angle_rad(q, q_hat)
    ref = [
        Quaternion.distance(Quaternion(a[[3, 0, 1, 2]]), Quaternion(b[[3, 0, 1, 2]]))
        for a, b in zip(q, q_hat, strict=True)
    ]
    np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-14)
    assert np.all(np.rad2deg(ours[:20]) > 150)


def test_geodesic_is_the_rotation_angle_and_ignores_sign():
    rng = np.random.default_rng(2)
    q = _random_unit(rng, 100)
    angles = rng.uniform(0, np.pi, 100)
    axis = normalise(np.column_stack([rng.normal(size=(100, 3)), np.zeros(100)]))[:, :3]
    delta = np.column_stack([axis * np.sin(angles / 2)[:, None], np.cos(angles / 2)])
    q2 = multiply(q, delta)
    np.testing.assert_allclose(geodesic_angle_rad(q, q2), angles, atol=1e-7)
    np.testing.assert_allclose(geodesic_angle_rad(q, -3.0 * q2), angles, atol=1e-7)
    assert angle_error_deg(q[:1], -q[:1])[0] == pytest.approx(0.0, abs=1e-5)


def test_sign_continuous():
    q = np.array([[0, 0, 0, 1.0], [0, 0, 0.1, -0.99], [0, 0, 0.2, -0.98], [0, 0, -0.3, 0.95]])
    out = sign_continuous(q)
    assert np.all(np.sum(out[1:] * out[:-1], axis=1) > 0)
    np.testing.assert_allclose(np.abs(out), np.abs(q))


def test_summary_counts_and_percentile():
    ang = np.array([1.0, 10.0, 10.5, 45.0, 46.0] + [0.0] * 95)
    s = summarise(np.full(100, 0.002), ang)
    assert s["n_gt10"] == 3 and s["n_gt45"] == 1
    assert s["p99_ang_deg"] == pytest.approx(np.percentile(ang, 99))
    assert s["max_ang_deg"] == 46.0
    assert s["rmse_pos_m"] == pytest.approx(0.002)
    with pytest.raises(ValueError, match="unknown angle metric"):
        angle_error_deg(ang[:1, None] * [0, 0, 0, 1], ang[:1, None] * [0, 0, 0, 1], "euler")


def test_slerp_equals_scipy():
    from scipy.spatial.transform import Rotation, Slerp

    from predictor.quaternion import slerp

    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.01, 0.02, 300))
    q = normalise(np.cumsum(rng.normal(0, 0.05, (300, 4)), axis=0) + [0, 0, 0, 1])
    q[100:] *= -1  # a HoloLens-style sign flip
    q[200] = q[199] * [1, 1, 1, 1]  # two equal knots: the small-angle branch
    query = np.concatenate([rng.uniform(t[0], t[-1], 2000), t])
    ref = Slerp(t, Rotation.from_quat(q))(query).as_quat()
    np.testing.assert_allclose(slerp(t, q, query), ref, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="within"):
        slerp(t, q, np.array([t[-1] + 1]))


def test_rotate_matches_scipy_for_either_sign():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(4)
    q = _random_unit(rng, 100)
    v = np.array([0.0, -0.015, 0.08])
    expected = Rotation.from_quat(q).apply(v)
    np.testing.assert_allclose(rotate(q, v), expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(rotate(-q, v), expected, rtol=0, atol=1e-15)
    vs = rng.normal(size=(100, 3))
    np.testing.assert_allclose(rotate(q, vs), Rotation.from_quat(q).apply(vs), rtol=0, atol=1e-13)
