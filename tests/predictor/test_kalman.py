"""``kalman``: the damped-Singer position filter and the error-state orientation filter (predictor/kalman.py).

The oracle is a straightforward implementation: filterpy ``KalmanFilter`` per axis, F from scipy's matrix exponential,
Q by adaptive quadrature, orientation handled with scipy ``Rotation``."""

from __future__ import annotations

import functools
import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from scipy.integrate import quad_vec
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from predictor.kalman import AxisModel, KalmanParams, KalmanPredictor

VERTICAL = 1


def angle_rad(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Rotation angle between orientations, accurate near zero."""
    return (Rotation.from_quat(np.atleast_2d(q1)).inv() * Rotation.from_quat(np.atleast_2d(q2))).magnitude()


def smooth_motion(t: np.ndarray) -> SimpleNamespace:
    """A head-like motion: walking, bobbing and turning as sums of sinusoids (m, rad)."""
    p = np.stack(
        [0.5 * np.sin(0.7 * t) + 0.05 * np.sin(3.1 * t), 1.6 + 0.02 * np.sin(5.0 * t), 0.4 * np.cos(0.5 * t)], 1
    )
    rv = np.stack([0.2 * np.sin(1.3 * t), 1.2 * np.sin(0.9 * t) + 0.3 * np.sin(2.7 * t), 0.1 * np.sin(1.9 * t)], 1)
    return SimpleNamespace(t_s=t, position_m=p, orientation_xyzw=Rotation.from_rotvec(rv).as_quat())


def constant_motion(t: np.ndarray, lever_m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> SimpleNamespace:
    """A constant world-frame angular velocity from a tilted start, and a head pivot in linear motion; the
    headset sits ``lever_m`` from the pivot in the head frame (zero: the headset itself moves linearly)."""
    v = np.array([0.4, -0.1, 0.25])
    w = np.array([0.3, 1.2, -0.5])
    q0 = Rotation.from_euler("xyz", [10, -30, 5], degrees=True)

    def at(s):
        rot = Rotation.from_rotvec(np.multiply.outer(s, w)) * q0
        return np.array([0.1, 1.6, -0.2]) + np.multiply.outer(s, v) + rot.apply(lever_m), rot.as_quat()

    p, q = at(t)
    return SimpleNamespace(t_s=t, position_m=p, orientation_xyzw=q, at=at)


def jittered_times(n: int, seed: int = 0, period_s: float = 1 / 60) -> np.ndarray:
    """~60 Hz with the HoloLens' jitter (+-1 ms) and an occasional dropped frame."""
    rng = np.random.default_rng(seed)
    dt = period_s + rng.uniform(-0.001, 0.001, n)
    dt[rng.random(n) < 0.03] += period_s
    return np.cumsum(dt)


def without_lever(params: KalmanParams) -> KalmanParams:
    """The same filter on the headset position itself (no pivot lever)."""
    return replace(params, pivot_to_device_m=(0.0, 0.0, 0.0))


def undamped(params: KalmanParams) -> KalmanParams:
    """The same filter with every rate damping switched off (velocity_tau_s = inf)."""
    fields = ("pos_horizontal", "pos_vertical", "rot_horizontal", "rot_vertical")
    return replace(params, **{f: replace(getattr(params, f), velocity_tau_s=math.inf) for f in fields})


# ------------------------------------------------------------------------------------------------ the oracle
def generator(m: AxisModel) -> np.ndarray:
    b = 0.0 if math.isinf(m.velocity_tau_s) else 1.0 / m.velocity_tau_s
    return np.array([[0.0, 1.0, 0.0], [0.0, -b, 1.0], [0.0, 0.0, -1.0 / m.accel_tau_s]])


@functools.cache
def process_noise(m: AxisModel, dt: float) -> np.ndarray:
    """Q = jerk_psd * int_0^dt expm(A u) e3 e3^T expm(A u)^T du by adaptive quadrature (Van Loan's block
    exponential loses digits when dt spans many acceleration time constants)."""
    a = generator(m)

    def outer(u: float) -> np.ndarray:
        col = expm(a * u)[:, 2]
        return np.outer(col, col)

    return m.jerk_psd * quad_vec(outer, 0.0, dt, epsabs=0.0, epsrel=1e-11, norm="max")[0]


class OracleFilter:
    """Three filterpy filters (one per axis) of position or of the orientation error state, with the measurement
    noise adapted as predictor/noise_adaptation.py says (written out here from its docstring's equations)."""

    def __init__(self, params: KalmanParams, rotation: bool) -> None:
        self.params, self.rotation = params, rotation
        if rotation:
            h, v = params.rot_horizontal, params.rot_vertical
            self.noise = params.rot_noise
        else:
            h, v = params.pos_horizontal, params.pos_vertical
            self.noise = params.pos_noise
        self.models = [v if i == VERTICAL else h for i in range(3)]
        self.prior = np.array([m.measurement_std**2 for m in self.models])
        self.var = self.prior.copy()  # per axis; the two horizontal axes always share theirs
        self.moments = {"h": [0.0, 0.0], "v": [0.0, 0.0]}  # c0, c1 per group
        self.prev = None
        self.t = None

    def _start(self, t: float, z: np.ndarray) -> None:
        self.kfs = []
        for i, m in enumerate(self.models):
            kf = KalmanFilter(dim_x=3, dim_z=1)
            kf.x = np.array([[0.0 if self.rotation else z[i]], [0.0], [0.0]])
            kf.P = np.diag([self.var[i], m.rate_var0, m.accel_var0])
            kf.R = np.array([[self.var[i]]])
            kf.H = np.array([[1.0, 0.0, 0.0]])
            self.kfs.append(kf)
        self.q = Rotation.from_quat(z) if self.rotation else None
        self.t = t
        self.prev = None

    def _adapt(self, r: np.ndarray, dt: float) -> None:
        prev, self.prev = self.prev, r.copy()
        if self.noise is None or prev is None:
            return
        a = min(1.0, dt / self.noise.window_s)
        for group, axes, target in (
            ("h", [0, 2], self.noise.target_horizontal),
            ("v", [VERTICAL], self.noise.target_vertical),
        ):
            c = self.moments[group]
            c[0] += a * (float(np.sum(r[axes] ** 2 + prev[axes] ** 2)) / 2 - c[0])
            c[1] += a * (float(np.sum(r[axes] * prev[axes])) - c[1])
            if c[0] > 0:
                var = self.var[axes[0]] * math.exp(self.noise.rate_per_s * dt * (target - c[1] / c[0]))
                lo, hi = self.prior[axes[0]] * self.noise.min_factor**2, self.prior[axes[0]] * self.noise.max_factor**2
                self.var[axes] = min(max(var, lo), hi)
        for i, kf in enumerate(self.kfs):
            kf.R = np.array([[self.var[i]]])

    def update(self, t: float, z: np.ndarray) -> None:
        if self.t is None or t - self.t > self.params.gap_reset_s:
            self._start(t, z)
            return
        dt = t - self.t
        self.t = t
        for kf, m in zip(self.kfs, self.models, strict=True):
            kf.F = expm(generator(m) * dt)
            kf.Q = process_noise(m, round(dt, 5))  # the filter computes Q at the step rounded to 10 us
            kf.predict()
        moved = np.array([kf.x[0, 0] for kf in self.kfs])
        if self.rotation:
            q_pred = Rotation.from_rotvec(moved) * self.q
            r = (Rotation.from_quat(z) * q_pred.inv()).as_rotvec()
            for kf in self.kfs:
                kf.x[0, 0] = 0.0
        else:
            r = z - moved
        if np.linalg.norm(r) > (self.params.jump_rad if self.rotation else self.params.jump_m):
            if self.rotation:
                self.q = Rotation.from_quat(z)
            else:
                for i, kf in enumerate(self.kfs):
                    kf.x[0, 0] = z[i]
            self.prev = None
            return
        for i, kf in enumerate(self.kfs):
            kf.update(np.array([[kf.x[0, 0] + r[i]]]))
        if self.rotation:
            turn = np.array([kf.x[0, 0] for kf in self.kfs])
            self.q = Rotation.from_rotvec(turn) * q_pred
            for kf in self.kfs:
                kf.x[0, 0] = 0.0
        self._adapt(r, dt)

    def predict(self, h: float) -> np.ndarray:
        d = np.array([(expm(generator(m) * h) @ kf.x)[0, 0] for kf, m in zip(self.kfs, self.models, strict=True)])
        if self.rotation:
            return (Rotation.from_rotvec(d) * self.q).as_quat()
        return d


# ------------------------------------------------------------------------------------------------ tests
@pytest.mark.parametrize("adaptation", ["default", "fixed noise"])
def test_matches_the_filterpy_oracle_on_uneven_samples_with_a_gap_and_sign_flips(adaptation):
    t = np.round(jittered_times(300, seed=2) * 2000.0) / 2000.0  # 0.5 ms ticks, as the HoloLens stamps quantise
    t[200:] += 0.4  # a gap longer than gap_reset_s: both reset (the learnt noise stays)
    m = smooth_motion(t)
    rng = np.random.default_rng(5)
    z_p = m.position_m + rng.normal(0, 0.001, m.position_m.shape)
    z_q = (Rotation.from_rotvec(rng.normal(0, 0.002, (len(t), 3))) * Rotation.from_quat(m.orientation_xyzw)).as_quat()
    z_q *= np.where(rng.random(len(t)) < 0.1, -1.0, 1.0)[:, None]
    params = KalmanParams() if adaptation == "default" else KalmanParams(pos_noise=None, rot_noise=None)
    lever = np.array(params.pivot_to_device_m)
    assert np.linalg.norm(lever) > 0.01  # the default filters the head pivot: the oracle must too
    kalman = KalmanPredictor(params)
    pos_oracle, rot_oracle = OracleFilter(params, False), OracleFilter(params, True)
    for k in range(len(t)):
        kalman.update(t[k], z_p[k], z_q[k])
        pos_oracle.update(t[k], z_p[k] - Rotation.from_quat(z_q[k]).apply(lever))
        rot_oracle.update(t[k], z_q[k])
        pose = kalman.predict(t[k] + 0.06)
        q_pred = rot_oracle.predict(0.06)
        p_pred = pos_oracle.predict(0.06) + Rotation.from_quat(q_pred).apply(lever)
        np.testing.assert_allclose(pose.position_m, p_pred, rtol=0, atol=1e-9)
        assert angle_rad(pose.orientation_xyzw, q_pred)[0] < 1e-8
    if adaptation == "default":  # the noisy measurements made both filters raise their noise well above the prior
        assert rot_oracle.var.min() > 10 * rot_oracle.prior.max()
        np.testing.assert_allclose(kalman._covs[2].measurement_var, rot_oracle.var[0], rtol=1e-9)
        np.testing.assert_allclose(kalman._covs[3].measurement_var, rot_oracle.var[1], rtol=1e-9)


def test_a_sign_flip_of_the_input_changes_no_prediction():
    t = jittered_times(200, seed=3)
    m = smooth_motion(t)
    flipped = m.orientation_xyzw.copy()
    flipped[20:35] *= -1
    flipped[80] *= -1
    flipped[150:] *= -1
    a, b = KalmanPredictor(), KalmanPredictor()
    for k in range(len(t)):
        a.update(t[k], m.position_m[k], m.orientation_xyzw[k])
        b.update(t[k], m.position_m[k], flipped[k])
        pa, pb = a.predict(t[k] + 0.06), b.predict(t[k] + 0.06)
        np.testing.assert_array_equal(pa.position_m, pb.position_m)
        assert angle_rad(pa.orientation_xyzw, pb.orientation_xyzw)[0] < 1e-12


@pytest.mark.parametrize("lever", ["none", "default"])
def test_constant_velocity_motion_is_predicted_exactly_by_the_undamped_filter_at_any_sampling(lever):
    """With no lever, a headset in linear motion; with the default lever, a head pivot in linear motion while the
    head turns steadily (the headset then swings on the lever): both predicted exactly."""
    params = undamped(KalmanParams() if lever == "default" else without_lever(KalmanParams()))
    for t in (np.arange(120) / 60.0, jittered_times(120, seed=7)):
        m = constant_motion(t, params.pivot_to_device_m)
        kalman = KalmanPredictor(params)
        for k in range(len(t)):
            kalman.update(t[k], m.position_m[k], m.orientation_xyzw[k])
            if t[k] < 1.0:  # warm-up: the filter's velocity converges from its prior
                continue
            for lat in (0.02, 0.1):
                pose = kalman.predict(t[k] + lat)
                p, q = m.at(t[k] + lat)
                np.testing.assert_allclose(pose.position_m, p, rtol=0, atol=1e-9)
                assert angle_rad(pose.orientation_xyzw, q)[0] < 1e-9


def test_the_default_damps_a_steady_motion_as_its_model_says():
    """The fitted default lets the rate of the damped axes relax (velocity_tau_s): on a steady motion it predicts
    v * tau * (1 - exp(-h / tau)) ahead rather than v * h, whatever the sampling (the position check on the
    headset without the pivot lever, whose swing would add the turn's)."""
    params = without_lever(KalmanParams())
    ends = []
    for t in (np.arange(180) / 60.0, jittered_times(180, seed=8)):
        m = constant_motion(t)
        kalman = KalmanPredictor(params)
        for k in range(len(t)):
            kalman.update(t[k], m.position_m[k], m.orientation_xyzw[k])
        last = kalman.predict(t[-1])
        ahead = kalman.predict(t[-1] + 0.06)
        step = ahead.position_m - last.position_m
        turn = Rotation.from_quat(ahead.orientation_xyzw) * Rotation.from_quat(last.orientation_xyzw).inv()
        ends.append((step, turn.as_rotvec()))
    (step_even, turn_even), (step_uneven, turn_uneven) = ends
    # the same motion sampled evenly and unevenly predicts the same
    np.testing.assert_allclose(step_even, step_uneven, rtol=0.02, atol=1e-5)
    np.testing.assert_allclose(turn_even, turn_uneven, rtol=0.02, atol=1e-5)
    v = np.array([0.4, -0.1, 0.25])
    for i, model in enumerate((params.pos_horizontal, params.pos_vertical, params.pos_horizontal)):
        tau = model.velocity_tau_s
        expected = 0.06 if math.isinf(tau) else tau * (1 - math.exp(-0.06 / tau))
        assert ends[0][0][i] / v[i] == pytest.approx(expected, rel=0.05), (i, tau)


def test_uneven_sampling_of_the_same_motion_predicts_the_same():
    """A smooth motion sampled at 60 Hz evenly and with jitter and dropped frames: the predictions made at the
    even times (from the uneven filter's last state) agree to a small fraction of the motion over LAT."""
    even = np.arange(0, 6.0, 1 / 60)
    uneven = jittered_times(340, seed=11)
    uneven = uneven[uneven < 6.0]
    errs = {}
    for name, t in (("even", even), ("uneven", uneven)):
        m = smooth_motion(t)
        truth = smooth_motion(t + 0.06)
        pos, quat = KalmanPredictor().predict_trace(m, 0.06)
        keep = t > 1.0
        errs[name] = (
            np.linalg.norm(pos - truth.position_m, axis=1)[keep].mean(),
            angle_rad(quat, truth.orientation_xyzw)[keep].mean(),
        )
        motion = np.linalg.norm(truth.position_m - m.position_m, axis=1)[keep].mean()
        turn = angle_rad(truth.orientation_xyzw, m.orientation_xyzw)[keep].mean()
        assert errs[name][0] < 0.2 * motion and errs[name][1] < 0.2 * turn
    assert errs["uneven"][0] == pytest.approx(errs["even"][0], rel=0.25)
    assert errs["uneven"][1] == pytest.approx(errs["even"][1], rel=0.25)


def test_a_long_gap_resets_cleanly_and_a_short_one_does_not():
    params = KalmanParams()
    t = np.arange(60) / 60.0
    m = constant_motion(t)
    for gap, resets in ((params.gap_reset_s * 2, True), (params.gap_reset_s * 0.5, False)):
        kalman = KalmanPredictor(params)
        for k in range(len(t)):
            kalman.update(t[k], m.position_m[k], m.orientation_xyzw[k])
        t_after = t[-1] + gap
        p_after, q_after = m.at(t_after)
        kalman.update(t_after, p_after, q_after)
        pose = kalman.predict(t_after + 0.1)
        if resets:  # nothing stale survives: the prediction is the new measurement
            np.testing.assert_allclose(pose.position_m, p_after, atol=1e-12)
            assert angle_rad(pose.orientation_xyzw, q_after)[0] < 1e-12
        else:  # the motion is still extrapolated
            assert np.linalg.norm(pose.position_m - p_after) > 0.02
            assert angle_rad(pose.orientation_xyzw, q_after)[0] > 0.05


def test_a_tracking_relocalisation_re_anchors_and_keeps_the_motion():
    t = np.arange(120) / 60.0
    m = constant_motion(t)
    shifted = m.position_m.copy()
    shifted[80:] += np.array([2.8, 0.0, 1.1])  # trace 8 jumps like this
    a, b = KalmanPredictor(), KalmanPredictor()
    for k in range(len(t)):
        a.update(t[k], m.position_m[k], m.orientation_xyzw[k])
        b.update(t[k], shifted[k], m.orientation_xyzw[k])
        if k >= 80:
            step_a = a.predict(t[k] + 0.06).position_m - a.predict(t[k]).position_m
            step_b = b.predict(t[k] + 0.06).position_m - b.predict(t[k]).position_m
            np.testing.assert_allclose(step_b, step_a, atol=0.002)
            np.testing.assert_allclose(
                b.predict(t[k]).position_m - shifted[k], a.predict(t[k]).position_m - m.position_m[k], atol=0.002
            )


def test_batch_path_gives_the_online_numbers():
    t = jittered_times(300, seed=13)
    t[200:] += 0.5
    m = smooth_motion(t)
    m.orientation_xyzw[::7] *= -1
    lats = [0.02, 0.06, 0.1]
    batch = KalmanPredictor().predict_trace_lats(m, lats)
    online = KalmanPredictor()
    for k in range(len(t)):
        online.update(t[k], m.position_m[k], m.orientation_xyzw[k])
        for j, lat in enumerate(lats):
            pose = online.predict(t[k] + lat)
            np.testing.assert_allclose(batch[j][0][k], pose.position_m, rtol=0, atol=1e-12)
            np.testing.assert_allclose(batch[j][1][k], pose.orientation_xyzw, rtol=0, atol=1e-12)
    for _, q in batch:
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)


def test_bad_input_is_refused_clearly():
    kalman = KalmanPredictor()
    with pytest.raises(RuntimeError, match="before any update"):
        kalman.predict(0.0)
    kalman.update(1.0, [0.0, 1.6, 0.0], [0.0, 0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="older than the last one"):
        kalman.update(0.5, [0.0, 1.6, 0.0], [0.0, 0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="non-finite or zero"):
        kalman.update(1.1, [0.0, math.inf, 0.0], [0.0, 0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="non-finite or zero"):
        kalman.update(1.1, [0.0, 1.6, 0.0], [0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="gap_reset_s"):
        KalmanParams(gap_reset_s=0.0)
    with pytest.raises(ValueError, match="velocity_tau_s"):
        AxisModel(-1.0, 0.01, 1.0, 1.0, 1.0, 1.0)
    for lever in ((0.0, 0.08), (0.0, math.nan, 0.08), [0.0, 0.0, 0.08]):
        with pytest.raises(ValueError, match="pivot_to_device_m must be a tuple of 3 finite numbers"):
            KalmanParams(pivot_to_device_m=lever)
