"""``cv``: constant-velocity extrapolation from the last two samples (position linearly, orientation on the rotation
manifold, q and -q one rotation)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from predictor.cv import ConstantVelocityPredictor


def constant_motion(t_s: np.ndarray) -> SimpleNamespace:
    """Linear motion (m) and a constant angular velocity (rad/s, world frame) from a tilted start: exact truth."""
    v = np.array([0.4, -0.1, 0.25])
    w = np.array([0.3, 1.2, -0.5])
    q0 = Rotation.from_euler("xyz", [10, -30, 5], degrees=True)
    p = np.array([0.1, 1.6, -0.2]) + t_s[:, None] * v
    q = (Rotation.from_rotvec(t_s[:, None] * w) * q0).as_quat()
    return SimpleNamespace(t_s=t_s, position_m=p, orientation_xyzw=q, v=v, w=w, q0=q0)


def truth(motion: SimpleNamespace, t_s: float) -> tuple[np.ndarray, np.ndarray]:
    p = np.array([0.1, 1.6, -0.2]) + t_s * motion.v
    q = (Rotation.from_rotvec(t_s * motion.w) * motion.q0).as_quat()
    return p, q


def angle_deg(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Rotation angle between orientations, accurate near zero (scipy's magnitude uses atan2, not acos)."""
    return np.degrees((Rotation.from_quat(np.atleast_2d(q1)).inv() * Rotation.from_quat(np.atleast_2d(q2))).magnitude())


def uneven_times(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.uniform(0.008, 0.03, n))


def test_constant_velocity_motion_is_extrapolated_exactly_with_uneven_steps():
    m = constant_motion(uneven_times(50))
    cv = ConstantVelocityPredictor()
    for k in range(len(m.t_s)):
        cv.update(m.t_s[k], m.position_m[k], m.orientation_xyzw[k])
        if k == 0:
            continue
        for lat in (0.02, 0.1):
            pose = cv.predict(m.t_s[k] + lat)
            p, q = truth(m, m.t_s[k] + lat)
            np.testing.assert_allclose(pose.position_m, p, atol=1e-12)
            assert angle_deg(pose.orientation_xyzw, q)[0] < 1e-9


def test_a_sign_flip_of_the_input_changes_no_prediction():
    m = constant_motion(uneven_times(40))
    flipped = m.orientation_xyzw.copy()
    flipped[5:9] *= -1
    flipped[20] *= -1
    a, b = ConstantVelocityPredictor(), ConstantVelocityPredictor()
    for k in range(len(m.t_s)):
        a.update(m.t_s[k], m.position_m[k], m.orientation_xyzw[k])
        b.update(m.t_s[k], m.position_m[k], flipped[k])
        pa, pb = a.predict(m.t_s[k] + 0.06), b.predict(m.t_s[k] + 0.06)
        np.testing.assert_allclose(pa.position_m, pb.position_m, atol=1e-15)
        assert angle_deg(pa.orientation_xyzw, pb.orientation_xyzw)[0] < 1e-9


def test_batch_path_gives_the_online_numbers_and_unit_quaternions():
    rng = np.random.default_rng(3)
    t = uneven_times(200, seed=4)
    t[50] = t[49]  # a repeated time stamp keeps the previous velocity
    trace = SimpleNamespace(
        t_s=t,
        position_m=np.cumsum(rng.normal(0, 0.01, (200, 3)), axis=0),
        orientation_xyzw=(Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.05, (200, 3)), axis=0))).as_quat()
        * rng.choice([-1.0, 1.0], (200, 1)),
    )
    lats = [0.02, 0.06, 0.1]
    batch = ConstantVelocityPredictor().predict_trace_lats(trace, lats)
    online = ConstantVelocityPredictor()
    for k in range(len(t)):
        online.update(t[k], trace.position_m[k], trace.orientation_xyzw[k])
        for j, lat in enumerate(lats):
            pose = online.predict(t[k] + lat)
            np.testing.assert_allclose(batch[j][0][k], pose.position_m, atol=1e-12)
            np.testing.assert_allclose(batch[j][1][k], pose.orientation_xyzw, atol=1e-12)
    for _, q in batch:
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)


def test_single_sample_predicts_no_motion_and_bad_input_is_refused_clearly():
    cv = ConstantVelocityPredictor()
    with pytest.raises(RuntimeError, match="before any update"):
        cv.predict(0.0)
    cv.update(1.0, [0.0, 1.0, 2.0], [0.0, 0.0, 0.0, 2.0])
    pose = cv.predict(1.05)
    np.testing.assert_allclose(pose.position_m, [0.0, 1.0, 2.0])
    np.testing.assert_allclose(pose.orientation_xyzw, [0.0, 0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="older than the last one"):
        cv.update(0.5, [0.0, 1.0, 2.0], [0.0, 0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="non-finite or zero"):
        cv.update(2.0, [np.nan, 1.0, 2.0], [0.0, 0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="non-finite or zero"):
        cv.update(2.0, [0.0, 1.0, 2.0], [0.0, 0.0, 0.0, 0.0])
