"""The quaternion toolkit: the plain-float fast path (predictor.quaternion_floats) against the vectorised one
(predictor.quaternion), and both against scipy.spatial.transform.Rotation. Quaternions scalar last (x, y, z, w)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from predictor import quaternion as qa
from predictor import quaternion_floats as qf

N = 500


@pytest.fixture
def rng():
    return np.random.default_rng(13)


def _unit(rng, n=N):
    return qa.normalise(rng.normal(size=(n, 4)))


def _rows(a: np.ndarray) -> list[tuple[float, ...]]:
    return [tuple(r) for r in a.tolist()]


def _rotvecs(rng, n=N):
    """Rotation vectors of every scale the filters meet: from 1e-14 rad (both small-angle branches) to pi."""
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return axis * (10.0 ** rng.uniform(-14, math.log10(math.pi), n))[:, None]


def _same_rotation(a, b, atol):
    """Equal up to the sign of the whole quaternion."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    sign = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    np.testing.assert_allclose(a, sign * b, rtol=0, atol=atol)


def test_multiply_conjugate_rotate_match_arrays_and_scipy(rng):
    a, b = _unit(rng), _unit(rng)
    v = rng.normal(size=(N, 3))
    prod = np.array([qf.multiply(x, y) for x, y in zip(_rows(a), _rows(b), strict=True)])
    np.testing.assert_array_equal(prod, qa.multiply(a, b))  # the same expression, the same bits
    _same_rotation(prod, (Rotation.from_quat(a) * Rotation.from_quat(b)).as_quat(), 1e-15)
    conj = np.array([qf.conjugate(x) for x in _rows(a)])
    np.testing.assert_array_equal(conj, qa.conjugate(a))
    _same_rotation(conj, Rotation.from_quat(a).inv().as_quat(), 1e-15)
    rot = np.array([qf.rotate(q, x) for q, x in zip(_rows(a), _rows(v), strict=True)])
    np.testing.assert_allclose(rot, qa.rotate(a, v), rtol=0, atol=1e-14)
    np.testing.assert_allclose(rot, Rotation.from_quat(a).apply(v), rtol=0, atol=1e-14)
    np.testing.assert_allclose(qa.to_matrix(a) @ v[..., None], rot[..., None], rtol=0, atol=1e-14)
    np.testing.assert_allclose(qa.to_matrix(a), Rotation.from_quat(a).as_matrix(), rtol=0, atol=1e-15)


def test_norm_normalise_and_the_zero_quaternion(rng):
    raw = rng.normal(size=(N, 4)) * 10.0 ** rng.uniform(-3, 3, (N, 1))
    unit = np.array([qf.normalise(q) for q in _rows(raw)])
    np.testing.assert_array_equal(unit, qa.normalise(raw))
    np.testing.assert_array_equal([qf.norm(q) for q in _rows(raw)], np.linalg.norm(raw, axis=1))
    np.testing.assert_allclose(unit, Rotation.from_quat(raw).as_quat(canonical=False), rtol=0, atol=1e-15)
    assert qf.normalise((0.0, 0.0, 0.0, 0.0)) == qf.IDENTITY == tuple(qa.normalise(np.zeros(4)))
    assert [qf.normalise_or_none(q) for q in _rows(raw)] == [qf.normalise(q) for q in _rows(raw)]
    for bad in ((0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0), (0.0, math.inf, 0.0, 1.0)):
        assert qf.normalise_or_none(bad) is None
    assert qf.norm((math.inf, 0.0, 0.0, 1.0)) == math.inf
    assert qf.as_floats(np.array([1, 2, 3])) == [1.0, 2.0, 3.0] and qf.as_floats((1, 2)) == [1.0, 2.0]


def test_exp_and_log_match_arrays_and_scipy(rng):
    rv = _rotvecs(rng)
    for small in (qa.EXP_SMALL_ANGLE_RAD, 1e-12):
        scalar = np.array([qf.exp_rotvec(r, small) for r in _rows(rv)])
        np.testing.assert_allclose(scalar, qa.exp_rotvec(rv, small), rtol=0, atol=2e-16)
        np.testing.assert_allclose(scalar, Rotation.from_rotvec(rv).as_quat(), rtol=0, atol=2e-16)
    q = qa.exp_rotvec(rv)
    q[::2] *= -1.0  # the shortest rotation whatever the sign
    logs = np.array([qf.log_shortest(x) for x in _rows(q)])
    np.testing.assert_allclose(logs, qa.log_shortest(q), rtol=1e-14, atol=1e-300)
    np.testing.assert_allclose(logs, Rotation.from_quat(q).as_rotvec(), rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(logs, rv, rtol=1e-12, atol=1e-300)
    assert qf.log_shortest(qf.IDENTITY) == (0.0, 0.0, 0.0)
    assert qf.exp_rotvec((0.0, 0.0, 0.0)) == qf.IDENTITY


def test_the_small_angle_branches_are_the_filters(rng):
    """The Taylor branch below the threshold, sin(a/2)/a above it, and below 1e-12 cv's factor is exactly 1/2."""
    a = 5e-7
    assert qf.exp_rotvec((a, 0.0, 0.0))[0] == (0.5 - a * a / 48.0) * a
    assert qf.exp_rotvec((a, 0.0, 0.0), 1e-12)[0] == math.sin(0.5 * a) / a * a
    for a in (1e-13, 9.99e-13, 1e-12):
        assert qf.exp_rotvec((a, 0.0, 0.0), 1e-12)[0] == 0.5 * a
    s = 1e-13
    assert qf.log_shortest((s, 0.0, 0.0, 1.0)) == (2.0 * s, 0.0, 0.0)


def test_angular_velocity(rng):
    q0 = _unit(rng)
    w_true = rng.normal(size=(N, 3))
    dt = rng.uniform(0.001, 0.05, N)
    q1 = qa.multiply(qa.exp_rotvec(w_true * dt[:, None]), q0)
    q1[1::3] *= -1.0
    arrays = qa.angular_velocity(q0, q1, dt)
    scalar = np.array([qf.angular_velocity(a, b, d) for a, b, d in zip(_rows(q0), _rows(q1), dt, strict=True)])
    np.testing.assert_allclose(scalar, arrays, rtol=0, atol=1e-12)
    np.testing.assert_allclose(arrays, w_true, rtol=0, atol=1e-9)
    rel = (Rotation.from_quat(q1) * Rotation.from_quat(q0).inv()).as_rotvec() / dt[:, None]
    np.testing.assert_allclose(arrays, rel, rtol=0, atol=1e-9)
    np.testing.assert_allclose(qa.angular_velocity(q0, q0, 0.01), 0.0, atol=1e-12)


def test_angles_match_arrays_and_scipy(rng):
    a, b = _unit(rng), _unit(rng)
    b[::3] *= -2.5  # either sign, any norm
    ref = (Rotation.from_quat(a).inv() * Rotation.from_quat(b)).magnitude()
    geo = np.array([qf.geodesic_angle_rad(x, y) for x, y in zip(_rows(a), _rows(b), strict=True)])
    np.testing.assert_allclose(geo, qa.geodesic_angle_rad(a, b), rtol=0, atol=1e-12)
    np.testing.assert_allclose(geo, ref, rtol=0, atol=1e-12)
    deg = [qf.geodesic_angle_deg(x, y) for x, y in zip(_rows(a), _rows(b), strict=True)]
    np.testing.assert_allclose(deg, np.degrees(ref), rtol=0, atol=1e-10)
    np.testing.assert_allclose(qa.geodesic_angle_deg(a, b), np.degrees(ref), rtol=0, atol=1e-10)
    bu = qa.normalise(b)
    np.testing.assert_allclose(qa.geodesic_angle_rad(a, bu, assume_unit=True), ref, rtol=0, atol=1e-12)
    rel = qa.multiply(qa.conjugate(a), b)
    np.testing.assert_allclose(qa.rotation_angle_rad(rel), ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose([qf.rotation_angle_rad(r) for r in _rows(rel)], ref, rtol=0, atol=1e-12)
    # tiny angles: the atan2 form is exact where the arccos one is not
    tiny = qa.exp_rotvec(np.array([[3e-9, 0.0, 0.0]]))
    assert qf.rotation_angle_rad(tuple(tiny[0])) == pytest.approx(3e-9, rel=1e-12)
    assert qf.geodesic_angle_rad(qf.IDENTITY, (0.0, 0.0, 0.0, 0.0)) == 0.0


def test_mirror_z_is_s_r_s(rng):
    q = _unit(rng)
    s = np.diag([1.0, 1.0, -1.0])
    mirrored = qa.mirror_z(q)
    np.testing.assert_allclose(
        Rotation.from_quat(mirrored).as_matrix(), s @ Rotation.from_quat(q).as_matrix() @ s, atol=1e-15
    )
    np.testing.assert_array_equal([qf.mirror_z(x) for x in _rows(q)], mirrored)
    np.testing.assert_array_equal(qa.mirror_z(mirrored), q)


def test_scalar_slerp_matches_arrays_and_scipy(rng):
    q0 = _unit(rng)
    q1 = qa.multiply(qa.exp_rotvec(_rotvecs(rng)), q0)  # every distance, down to the small-angle branch
    q1[::2] *= -1.0
    u = rng.uniform(0, 1, N)
    scalar = np.array([qf.slerp(a, b, x) for a, b, x in zip(_rows(q0), _rows(q1), u, strict=True)])
    for i in range(0, N, 25):
        ref = Slerp([0.0, 1.0], Rotation.from_quat([q0[i], q1[i]]))([u[i]]).as_quat()[0]
        np.testing.assert_allclose(
            scalar[i], qa.slerp(np.array([0.0, 1.0]), np.stack([q0[i], q1[i]]), u[i : i + 1])[0], atol=1e-15
        )
        np.testing.assert_allclose(scalar[i], ref, atol=1e-15)
    assert qf.slerp(tuple(q0[0]), tuple(q1[0]), 0.0) == pytest.approx(tuple(q0[0]), abs=1e-16)
