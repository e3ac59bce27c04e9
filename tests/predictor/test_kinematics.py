"""Speeds against analytic motions: constant and sinusoidal rotation and translation, sign flips, jitter."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from predictor.evaluation.kinematics import angular_velocity_rad_s, euler_angles_deg, linear_velocity_m_s, speeds
from predictor.traces.loader import load_trace

RNG = np.random.default_rng(20200812)


def _uniform_t(duration_s: float = 2.0, step_s: float = 0.005) -> np.ndarray:
    return np.arange(0.0, duration_s + step_s / 2, step_s)


def _jittered_t(n: int = 400, step_s: float = 0.0165) -> np.ndarray:
    """Uneven steps like the HoloLens's: 15.5-17.7 ms with an occasional 100 ms gap."""
    steps = RNG.uniform(0.0155, 0.0177, n - 1)
    steps[::97] = 0.1
    return np.concatenate([[0.0], np.cumsum(steps)])


def _constant_rotation(t_s: np.ndarray, rate_deg_s: float) -> np.ndarray:
    axis = np.array([0.3, -0.8, 0.5])
    axis /= np.linalg.norm(axis)
    start = Rotation.from_euler("ZXY", [10.0, -20.0, 35.0], degrees=True)  # not identity: head frame matters
    return (start * Rotation.from_rotvec(np.outer(np.radians(rate_deg_s) * t_s, axis))).as_quat()


def _flip_some(q_xyzw: np.ndarray) -> np.ndarray:
    signs = np.where(RNG.random(len(q_xyzw)) < 0.3, -1.0, 1.0)
    return q_xyzw * signs[:, None]


@pytest.mark.parametrize("t_s", [_uniform_t(), _jittered_t()], ids=["uniform-5ms", "jittered"])
def test_constant_rotation_at_90_deg_per_s_gives_90_deg_per_s(t_s: np.ndarray) -> None:
    q = _constant_rotation(t_s, 90.0)
    pos = np.zeros((len(t_s), 3))
    s = speeds(t_s, pos, q)
    assert s.angular_deg_s.shape == (len(t_s) - 1,)
    np.testing.assert_allclose(s.angular_deg_s, 90.0, rtol=1e-9)
    np.testing.assert_allclose(s.linear_m_s, 0.0, atol=1e-12)
    np.testing.assert_allclose(s.t_s, 0.5 * (t_s[1:] + t_s[:-1]))


def test_quaternion_sign_flips_change_nothing() -> None:
    t_s = _uniform_t()
    # a varying rotation rate, so that smoothing actually mixes neighbouring steps
    angle_rad = 1.5 * np.sin(2 * np.pi * 0.7 * t_s)
    swing = Rotation.from_rotvec(np.outer(angle_rad, [0.0, 0.0, 1.0]))
    q = (Rotation.from_euler("y", 30, degrees=True) * swing).as_quat()
    flipped = _flip_some(q)
    assert np.any(np.sign(flipped[:, 3]) != np.sign(q[:, 3]))
    w = angular_velocity_rad_s(t_s, q)
    np.testing.assert_allclose(angular_velocity_rad_s(t_s, flipped), w, atol=1e-12)
    np.testing.assert_allclose(angular_velocity_rad_s(t_s, -q), w, atol=1e-12)


def test_sinusoidal_rotation_about_one_axis_matches_the_derivative() -> None:
    t_s = _uniform_t(4.0)
    amp_deg, f_hz = 40.0, 0.5
    angle_deg = amp_deg * np.sin(2 * np.pi * f_hz * t_s)
    q = Rotation.from_rotvec(np.outer(np.radians(angle_deg), [0.0, 1.0, 0.0])).as_quat()
    s = speeds(t_s, np.zeros((len(t_s), 3)), q)
    expected = np.abs(amp_deg * 2 * np.pi * f_hz * np.cos(2 * np.pi * f_hz * s.t_s))
    assert np.max(np.abs(s.angular_deg_s - expected)) < 0.05  # deg/s, out of a peak of 126 deg/s
    assert np.max(s.angular_deg_s) == pytest.approx(amp_deg * 2 * np.pi * f_hz, rel=1e-3)


@pytest.mark.parametrize("t_s", [_uniform_t(), _jittered_t()], ids=["uniform-5ms", "jittered"])
def test_constant_linear_velocity(t_s: np.ndarray) -> None:
    v = np.array([0.3, -0.4, 1.2])  # |v| = 1.3 m/s
    pos = np.array([1.0, 1.6, -2.0]) + np.outer(t_s, v)
    np.testing.assert_allclose(linear_velocity_m_s(t_s, pos), np.tile(v, (len(t_s) - 1, 1)), rtol=1e-9)
    q = np.tile([0.0, 0.0, 0.0, 1.0], (len(t_s), 1))
    s = speeds(t_s, pos, q)
    np.testing.assert_allclose(s.linear_m_s, 1.3, rtol=1e-9)
    np.testing.assert_allclose(s.angular_deg_s, 0.0, atol=1e-12)


def test_sinusoidal_translation_matches_the_derivative() -> None:
    t_s = _uniform_t(4.0)
    pos = np.zeros((len(t_s), 3))
    pos[:, 2] = 0.25 * np.sin(2 * np.pi * 0.8 * t_s)
    s = speeds(t_s, pos, np.tile([0.0, 0.0, 0.0, 1.0], (len(t_s), 1)))
    expected = np.abs(0.25 * 2 * np.pi * 0.8 * np.cos(2 * np.pi * 0.8 * s.t_s))
    assert np.max(np.abs(s.linear_m_s - expected)) < 1e-3  # m/s, out of a peak of 1.26 m/s


def test_smoothing_removes_measurement_noise() -> None:
    t_s = _uniform_t(4.0)
    pos = np.outer(t_s, [0.5, 0.0, 0.0]) + RNG.normal(0.0, 2e-4, (len(t_s), 3))  # 0.2 mm noise
    raw = np.linalg.norm(np.diff(pos, axis=0) / 0.005, axis=1)
    smooth = speeds(t_s, pos, np.tile([0.0, 0.0, 0.0, 1.0], (len(t_s), 1))).linear_m_s
    assert np.std(smooth - 0.5) < 0.3 * np.std(raw - 0.5)


def test_short_series_shrink_the_window() -> None:
    t_s = _uniform_t(0.02)  # 5 samples, 4 steps: window 29 does not fit
    q = _constant_rotation(t_s, 90.0)
    s = speeds(t_s, np.outer(t_s, [1.0, 0.0, 0.0]), q)
    np.testing.assert_allclose(s.angular_deg_s, 90.0, rtol=1e-9)
    np.testing.assert_allclose(s.linear_m_s, 1.0, rtol=1e-9)


def test_euler_angles_unwrap_a_full_yaw_turn() -> None:
    t_s = _uniform_t(4.0)
    yaw_deg = 180.0 * t_s  # two full turns about +y (up)
    q = _flip_some(Rotation.from_rotvec(np.outer(np.radians(yaw_deg), [0.0, 1.0, 0.0])).as_quat())
    ypr = euler_angles_deg(q)
    np.testing.assert_allclose(ypr[:, 0], yaw_deg, atol=1e-9)
    np.testing.assert_allclose(ypr[:, 1:], 0.0, atol=1e-9)


def test_euler_angles_name_the_axes() -> None:
    q = Rotation.from_euler("ZXY", [5.0, -12.0, 30.0], degrees=True).as_quat()  # roll z, pitch x, yaw y
    np.testing.assert_allclose(euler_angles_deg(q[None, :])[0], [30.0, -12.0, 5.0], atol=1e-9)


def test_bad_input_says_what_was_wrong() -> None:
    q1 = np.array([[0.0, 0.0, 0.0, 1.0]])
    with pytest.raises(ValueError, match="at least 2 samples"):
        speeds(np.array([0.0]), np.zeros((1, 3)), q1)
    with pytest.raises(ValueError, match="sample 2 at 0.005 s follows 0.01 s"):
        speeds(np.array([0.0, 0.01, 0.005]), np.zeros((3, 3)), np.tile(q1, (3, 1)))
    with pytest.raises(ValueError, match=r"position_m must have shape \(3, 3\)"):
        linear_velocity_m_s(np.array([0.0, 0.01, 0.02]), np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"orientation_xyzw must have shape \(3, 4\)"):
        angular_velocity_rad_s(np.array([0.0, 0.01, 0.02]), np.zeros((2, 4)))


def test_real_hololens_sign_flips_make_no_speed_spikes(hololens_dir: Path) -> None:
    raw = load_trace(hololens_dir / "1.csv")
    q = raw.orientation_xyzw
    flips = np.flatnonzero(np.sum(q[1:] * q[:-1], axis=1) < 0)  # the HoloLens's q -> -q jumps
    assert flips.size >= 1
    s = speeds(raw.t_s, raw.position_m, q)
    assert np.all(np.isfinite(s.angular_deg_s))
    # a flip read as motion would be ~180 deg in one 16 ms step (> 10,000 deg/s); heads turn < 1000 deg/s
    assert s.angular_deg_s.max() < 1000.0
    # and every step's speed equals that of the sign-continuous sequence
    continuous = q * np.where(np.cumsum(np.r_[0, np.sum(q[1:] * q[:-1], axis=1) < 0]) % 2, -1.0, 1.0)[:, None]
    np.testing.assert_allclose(speeds(raw.t_s, raw.position_m, continuous).angular_deg_s, s.angular_deg_s, atol=1e-9)
