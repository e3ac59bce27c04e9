"""``cv``: constant-velocity extrapolation from the last two samples, as shipping runtimes do it (ALVR, Monado).

Position: ``p(t) = p1 + (p1 - p0) * (t - t1) / (t1 - t0)``. Orientation: the relative rotation between the
last two samples, ``d = q1 * q0^-1`` (world frame, scalar last), taken as its shortest rotation vector ``r =
log(d)`` (so ``q`` and ``-q`` are one rotation), scaled on the rotation manifold to the look-ahead: ``q(t) =
exp(r * (t - t1) / (t1 - t0)) * q1``. With a single sample (or two at the same time) it predicts no motion."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from predictor import quaternion as quat
from predictor.base import Predictor
from predictor.pose import Pose
from predictor.quaternion_floats import angular_velocity, as_floats, exp_rotvec, multiply, normalise_or_none

#: cv's small-angle branch of exp (rad): below it the factor sin(a/2)/a is 1/2 (exactly, in floats); kalman's 1e-6
#: would change cv's numbers in their last bits
_EXP_SMALL_ANGLE_RAD = 1e-12


class ConstantVelocityPredictor(Predictor):
    """Constant linear and angular velocity from the last two measurements (quaternions scalar last)."""

    name = "cv"

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._t1: float | None = None
        self._p1: list[float] = [0.0, 0.0, 0.0]
        self._q1: Sequence[float] = (0.0, 0.0, 0.0, 1.0)
        self._v = (0.0, 0.0, 0.0)  # m/s
        self._w = (0.0, 0.0, 0.0)  # rad/s, world frame

    def update(self, t_s: float, position_m: np.ndarray, orientation_xyzw: np.ndarray) -> None:
        p = as_floats(position_m)
        q = as_floats(orientation_xyzw)
        q = normalise_or_none(q)
        if q is None or not (all(math.isfinite(c) for c in p) and math.isfinite(t_s)):
            raise ValueError(
                f"ConstantVelocityPredictor.update: non-finite or zero measurement at t_s={t_s!r}: "
                f"position_m={position_m!r}, orientation_xyzw={orientation_xyzw!r}"
            )
        t_s = float(t_s)
        if self._t1 is not None:
            dt = t_s - self._t1
            if dt < 0:
                raise ValueError(
                    f"ConstantVelocityPredictor.update: measurement at t_s={t_s} is older than the last one "
                    f"({self._t1}); measurements must come in time order"
                )
            if dt > 0:
                p0 = self._p1
                self._v = ((p[0] - p0[0]) / dt, (p[1] - p0[1]) / dt, (p[2] - p0[2]) / dt)
                self._w = angular_velocity(self._q1, q, dt)
        self._t1, self._p1, self._q1 = t_s, p, q

    def predict(self, t_s: float) -> Pose:
        if self._t1 is None:
            raise RuntimeError("ConstantVelocityPredictor.predict called before any update")
        h = t_s - self._t1
        p, v, w = self._p1, self._v, self._w
        pos = np.array((p[0] + v[0] * h, p[1] + v[1] * h, p[2] + v[2] * h))
        q = np.array(multiply(exp_rotvec((w[0] * h, w[1] * h, w[2] * h), _EXP_SMALL_ANGLE_RAD), self._q1))
        return Pose(t_s, pos, q / np.linalg.norm(q))  # numpy's norm, as cv always had: its numbers stay bit for bit

    def predict_trace(self, trace, lat_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The predictions made at every sample ``k`` of ``trace`` (samples ``0..k`` only) for ``t_k + lat_s``:
        positions (N, 3) in metres and unit quaternions (N, 4) scalar last; the numbers of the online path."""
        return self.predict_trace_lats(trace, [lat_s])[0]

    def predict_trace_lats(self, trace, lats_s) -> list[tuple[np.ndarray, np.ndarray]]:
        """:meth:`predict_trace` for several look-ahead times (seconds) at once, one ``(pos, quat)`` per LAT.

        ``trace`` has ``t_s`` (N,), ``position_m`` (N, 3), ``orientation_xyzw`` (N, 4, scalar last). Leaves the
        predictor holding the trace's last two samples, as if fed online."""
        t = np.asarray(trace.t_s, dtype=float)
        p = np.asarray(trace.position_m, dtype=float)
        q = np.asarray(trace.orientation_xyzw, dtype=float)
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
        n = len(t)
        v = np.zeros((n, 3))
        w = np.zeros((n, 3))
        if n > 1:
            dt = np.diff(t)
            if np.any(dt < 0):
                k = int(np.argmax(dt < 0)) + 1
                raise ValueError(f"ConstantVelocityPredictor: time goes backwards at sample {k} of the trace")
            moving = dt > 0
            safe_dt = np.where(moving, dt, 1.0)
            vk = (p[1:] - p[:-1]) / safe_dt[:, None]
            wk = quat.angular_velocity(q[:-1], q[1:], safe_dt)
            # a zero time step keeps the previous velocity (as the online path does): for each sample k >= 1 the
            # last sample j <= k reached by a positive step (0: none yet, zero velocity)
            last = np.maximum.accumulate(np.where(moving, np.arange(1, n), 0))
            v[1:] = np.vstack([np.zeros((1, 3)), vk])[last]
            w[1:] = np.vstack([np.zeros((1, 3)), wk])[last]
        out = []
        for lat_s in lats_s:
            out_q = quat.normalise(quat.multiply(quat.exp_rotvec(w * lat_s, _EXP_SMALL_ANGLE_RAD), q))
            out.append((p + v * lat_s, out_q))
        self.reset()
        if n:
            self._t1, self._p1, self._q1 = float(t[-1]), p[-1].tolist(), q[-1].tolist()
            self._v, self._w = tuple(v[-1].tolist()), tuple(w[-1].tolist())
        return out
