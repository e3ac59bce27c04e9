"""The paper's Kalman filter (Gül et al., ACM MM 2020), exactly as its published code ran it, and fast.

The reference runs filterpy's ``KalmanFilter(dim_x=14, dim_z=7)`` with the state interleaved
``[x, x', y, y', z, z', qw, qw', qx, qx', qy, qy', qz, qz']``, a constant-velocity F with ``dt`` = 5 ms,
``R = 1e-6 I``, ``Q = block_diag(Q_discrete_white_noise(2, dt, 1e3, block_size=3), Q_discrete_white_noise(2, dt,
4e6, block_size=4))``, ``x0 = 0``, ``P0 = I``, and resets ``x = 0, P = I`` whenever all four quaternion components
change sign from one sample to the next. The prediction for a look-ahead ``L`` is ``x + L x'`` per component.

Every matrix is block diagonal with 2x2 blocks, so the filter is seven independent 2-state filters; and the
covariance (hence the gain) does not depend on the measured values, only on the time steps and the resets. This
module therefore computes the gain sequence first (a scalar loop, converged after a few hundred steps at a fixed
step), and then every state at once: each step is an affine map of the previous state, and a log-depth prefix scan
composes them (:func:`affine_scan`). The filterpy filter is the test oracle
(tests/predictor/test_paper_filter.py).

With uneven samples (the online protocol) F and Q are built from each sample's actual time step; everything else
is unchanged. Quaternions are scalar last ``(x, y, z, w)`` at this module's boundary; the
``x, y, z, qw, qx, qy, qz`` component order stays inside.
"""

from __future__ import annotations

import numpy as np

from predictor.base import Predictor
from predictor.pose import Pose
from predictor.quaternion import normalise
from predictor.traces.types import Trace

DT_S = 0.005
VAR_R = 1e-6
VAR_Q_POS = 1e3
VAR_Q_QUAT = 4e6
#: relative change of the gain below which it counts as converged (a few ulp: the quaternion gain oscillates in
#: its last bit at 5 ms and never settles exactly)
_GAIN_RTOL = 4e-16


def to_components(position_m: np.ndarray, orientation_xyzw: np.ndarray) -> np.ndarray:
    """(N, 7) measurements in the filter's order ``x, y, z, qw, qx, qy, qz``."""
    pos = np.asarray(position_m, dtype=float).reshape(-1, 3)
    q = np.asarray(orientation_xyzw, dtype=float).reshape(-1, 4)
    return np.hstack([pos, q[:, 3:4], q[:, 0:3]])


def from_components(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split (N, 7) ``x, y, z, qw, qx, qy, qz`` values into positions (N, 3) and quaternions (N, 4), scalar last."""
    return z[:, 0:3], np.hstack([z[:, 4:7], z[:, 3:4]])


def sign_flip_resets(z: np.ndarray) -> np.ndarray:
    """(N,) bool: the reference's reset rule, ``-sign(q_prev) * sign(q) == 1`` for all four quaternion components
    (the previous sample starts as zeros, so sample 0 never triggers it)."""
    q = np.asarray(z, dtype=float)[:, 3:7]
    prev = np.vstack([np.zeros((1, 4)), q[:-1]])
    return np.all(-np.sign(prev) * np.sign(q) == 1, axis=1)


def riccati_step(p: tuple[float, float, float, float], dt: float, var_q: float, var_r: float):
    """One predict + update of a 2-state constant-velocity filter's covariance, in filterpy's order of operations.

    ``p`` is ``(P00, P01, P10, P11)``; returns ``(k0, k1, p_posterior)`` with the Kalman gain ``(k0, k1)``.
    """
    p00, p01, p10, p11 = p
    q00, q01, q11 = 0.25 * dt**4 * var_q, 0.5 * dt**3 * var_q, dt**2 * var_q
    a00, a01, a10, a11 = p00 + dt * p10, p01 + dt * p11, p10, p11  # F P
    p00, p01, p10, p11 = a00 + a01 * dt + q00, a01 + q01, a10 + a11 * dt + q01, a11 + q11  # F P F' + Q
    si = 1.0 / (p00 + var_r)
    k0, k1 = p00 * si, p10 * si
    i00, i10 = 1.0 - k0, -k1  # I - K H, Joseph form as filterpy
    b00, b01, b10, b11 = i00 * p00, i00 * p01, i10 * p00 + p10, i10 * p01 + p11
    post = (
        b00 * i00 + k0 * var_r * k0,
        b00 * i10 + b01 + k0 * var_r * k1,
        b10 * i00 + k1 * var_r * k0,
        b10 * i10 + b11 + k1 * var_r * k1,
    )
    return k0, k1, post


def gain_sequence(dt: float, var_q: float, var_r: float = VAR_R, max_steps: int = 100_000) -> np.ndarray:
    """(M, 2) gains after 0, 1, ... steps from ``P = I`` at a fixed ``dt``, up to and including the converged one
    (every later step uses the last row)."""
    p = (1.0, 0.0, 0.0, 1.0)
    gains: list[tuple[float, float]] = []
    for _ in range(max_steps):
        k0, k1, p = riccati_step(p, dt, var_q, var_r)
        if gains:
            g0, g1 = gains[-1]
            if abs(k0 - g0) <= _GAIN_RTOL * abs(k0) and abs(k1 - g1) <= _GAIN_RTOL * abs(k1):
                break
        gains.append((k0, k1))
    return np.array(gains)


def affine_scan(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``s_k = A_k s_(k-1) + b_k`` (``s_-1 = 0``) for every k at once by a log-depth prefix scan.

    Args:
        a: (N, 2, 2) transition matrices; ``A_k = 0`` starts afresh at step k (a reset).
        b: (N, 2, C) inputs for C independent filters sharing the transitions.
    Returns:
        (N, 2, C) states.
    """
    m00, m01, m10, m11 = (a[:, i, j].copy() for i in (0, 1) for j in (0, 1))
    c0 = b[:, 0, :].copy()
    c1 = b[:, 1, :].copy()
    n = len(a)
    s = 1
    while s < n:
        p00, p01, p10, p11 = m00[s:, None], m01[s:, None], m10[s:, None], m11[s:, None]
        c0_new = c0[s:] + p00 * c0[:-s] + p01 * c1[:-s]
        c1_new = c1[s:] + p10 * c0[:-s] + p11 * c1[:-s]
        c0[s:], c1[s:] = c0_new, c1_new
        q00, q01, q10, q11 = m00[:-s], m01[:-s], m10[:-s], m11[:-s]
        r00, r01, r10, r11 = m00[s:], m01[s:], m10[s:], m11[s:]
        n00, n01 = r00 * q00 + r01 * q10, r00 * q01 + r01 * q11
        n10, n11 = r10 * q00 + r11 * q10, r10 * q01 + r11 * q11
        m00[s:], m01[s:], m10[s:], m11[s:] = n00, n01, n10, n11
        s *= 2
    return np.stack([c0, c1], axis=1)


def _run(z: np.ndarray, dts: np.ndarray, gains: np.ndarray, resets: np.ndarray) -> np.ndarray:
    """States (N, 7, 2) of the seven filters given per-step time steps (N,), gains (N, 7, 2) and resets (N,).

    The exact per-step recursion is ``p = x + dt v; y = z - p; x = p + k0 y; v = v + k1 y``, an affine map of
    the previous state: ``A = [[1 - k0, (1 - k0) dt], [-k1, 1 - k1 dt]]``, ``b = (k0 z, k1 z)``.
    """
    n = len(z)
    states = np.empty((n, 7, 2))
    keep = (~resets).astype(float)
    for cols, g in ((slice(0, 3), gains[:, 0]), (slice(3, 7), gains[:, 3])):
        k0, k1 = g[:, 0], g[:, 1]
        a = np.empty((n, 2, 2))
        a[:, 0, 0] = (1.0 - k0) * keep
        a[:, 0, 1] = (1.0 - k0) * dts * keep
        a[:, 1, 0] = -k1 * keep
        a[:, 1, 1] = (1.0 - k1 * dts) * keep
        b = np.stack([k0[:, None] * z[:, cols], k1[:, None] * z[:, cols]], axis=1)
        s = affine_scan(a, b)
        states[:, cols, 0] = s[:, 0]
        states[:, cols, 1] = s[:, 1]
    return states


def _steps_since_reset(resets: np.ndarray) -> np.ndarray:
    n = len(resets)
    idx = np.arange(n)
    start = np.maximum.accumulate(np.where(resets, idx, 0))
    return idx - start


def filter_fixed_step(z: np.ndarray, dt: float = DT_S) -> np.ndarray:
    """Run the paper's filter over (N, 7) evenly spaced measurements. Returns the posterior states (N, 7, 2):
    ``[..., 0]`` the values, ``[..., 1]`` their rates (per second)."""
    z = np.asarray(z, dtype=float)
    n = len(z)
    resets = sign_flip_resets(z)
    since = _steps_since_reset(resets)
    gains = np.empty((n, 7, 2))
    for cols, var_q in ((slice(0, 3), VAR_Q_POS), (slice(3, 7), VAR_Q_QUAT)):
        seq = gain_sequence(dt, var_q)
        gains[:, cols] = seq[np.minimum(since, len(seq) - 1)][:, None, :]
    return _run(z, np.full(n, float(dt)), gains, resets)


def filter_uneven(t_s: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Run the paper's filter over (N, 7) measurements taken at times ``t_s`` (N,), building F and Q from each
    sample's actual time step (0 before the first sample). Returns the posterior states (N, 7, 2)."""
    t = np.asarray(t_s, dtype=float)
    z = np.asarray(z, dtype=float)
    n = len(z)
    resets = sign_flip_resets(z)
    dts = np.diff(t, prepend=t[0]) if n else t
    gains = np.empty((n, 7, 2))
    p_pos = p_quat = (1.0, 0.0, 0.0, 1.0)
    dt_list = dts.tolist()
    reset_list = resets.tolist()
    g_pos = []
    g_quat = []
    for k in range(n):
        if reset_list[k]:
            p_pos = p_quat = (1.0, 0.0, 0.0, 1.0)
        k0, k1, p_pos = riccati_step(p_pos, dt_list[k], VAR_Q_POS, VAR_R)
        g_pos.append((k0, k1))
        k0, k1, p_quat = riccati_step(p_quat, dt_list[k], VAR_Q_QUAT, VAR_R)
        g_quat.append((k0, k1))
    gains[:, 0:3] = np.array(g_pos)[:, None, :]
    gains[:, 3:7] = np.array(g_quat)[:, None, :]
    return _run(z, dts, gains, resets)


class KalmanPaperPredictor(Predictor):
    """The paper's 14-state filter as an online predictor.

    Args:
        dt_s: ``None`` (default) builds F and Q from each sample's actual time step (the online protocol and the
            live server); a number uses that fixed step for every sample, as the paper did (5 ms).

    :meth:`predict` returns a unit quaternion; :meth:`predict_trace` returns the filter's raw 4-vector, which is
    what the paper scored.
    """

    name = "kalman-paper"

    def __init__(self, dt_s: float | None = None) -> None:
        self.dt_s = dt_s
        self.reset()

    def reset(self) -> None:
        self._x = np.zeros(7)
        self._v = np.zeros(7)
        self._p_pos = (1.0, 0.0, 0.0, 1.0)
        self._p_quat = (1.0, 0.0, 0.0, 1.0)
        self._z_prev = np.zeros(7)
        self._t_last: float | None = None

    def update(self, t_s: float, position_m: np.ndarray, orientation_xyzw: np.ndarray) -> None:
        z = to_components(position_m, orientation_xyzw)[0]
        if self._t_last is not None and float(t_s) < self._t_last:
            raise ValueError(
                f"kalman-paper: measurement at {float(t_s)} s is older than the last one ({self._t_last} s)"
            )
        if np.all(-np.sign(self._z_prev[3:]) * np.sign(z[3:]) == 1):
            self._x = np.zeros(7)
            self._v = np.zeros(7)
            self._p_pos = self._p_quat = (1.0, 0.0, 0.0, 1.0)
        if self.dt_s is not None:
            dt = float(self.dt_s)
        else:
            dt = 0.0 if self._t_last is None else float(t_s) - self._t_last
        k0p, k1p, self._p_pos = riccati_step(self._p_pos, dt, VAR_Q_POS, VAR_R)
        k0q, k1q, self._p_quat = riccati_step(self._p_quat, dt, VAR_Q_QUAT, VAR_R)
        g0 = np.array([k0p] * 3 + [k0q] * 4)
        g1 = np.array([k1p] * 3 + [k1q] * 4)
        p = self._x + dt * self._v
        y = z - p
        self._x = p + g0 * y
        self._v = self._v + g1 * y
        self._z_prev = z
        self._t_last = float(t_s)

    def predict(self, t_s: float) -> Pose:
        if self._t_last is None:
            raise RuntimeError("kalman-paper: predict() before any update()")
        lat = float(t_s) - self._t_last
        pos, quat = from_components((self._x + lat * self._v)[None, :])
        return Pose(float(t_s), pos[0], normalise(quat[0]))

    def predict_trace_lats(self, trace: Trace, lats_s: list[float]) -> list[tuple[np.ndarray, np.ndarray]]:
        """:meth:`predict_trace` for several look-ahead times from one run of the filter."""
        states = self.states_trace(trace)
        return [from_components(states[..., 0] + lat * states[..., 1]) for lat in lats_s]

    def predict_trace(self, trace: Trace, lat_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Predictions made at every sample of ``trace`` for ``t_k + lat_s``, from a fresh filter (the state of
        this object is not touched). Returns ``(position_m (N, 3), raw quaternion xyzw (N, 4))``."""
        z = to_components(trace.position_m, trace.orientation_xyzw)
        states = filter_fixed_step(z, self.dt_s) if self.dt_s is not None else filter_uneven(trace.t_s, z)
        return from_components(states[..., 0] + lat_s * states[..., 1])

    def states_trace(self, trace: Trace) -> np.ndarray:
        """The posterior states (N, 7, 2) over ``trace`` (values and rates, order x, y, z, qw, qx, qy, qz)."""
        z = to_components(trace.position_m, trace.orientation_xyzw)
        return filter_fixed_step(z, self.dt_s) if self.dt_s is not None else filter_uneven(trace.t_s, z)
