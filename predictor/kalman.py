"""``kalman``: the default head-pose predictor. Damped-Singer Kalman filters with the real time step of every sample:
one on position, one error-state filter on the unit-quaternion orientation; the vertical axis and the two horizontal
axes have their own motion parameters.

Position (metres), per axis: state ``[p, v, a]`` under the damped Singer model (:mod:`predictor.singer_model`):
velocity relaxes with ``velocity_tau_s`` and integrates an Ornstein-Uhlenbeck acceleration (``accel_tau_s``, white
jerk of density ``jerk_psd``). The filtered point is the head's pivot (a neck model), not the headset: each
measurement is ``z = p_headset - R(q) l = p + N(0, measurement_std^2)`` with ``l = pivot_to_device_m`` (head frame,
m) and ``q`` the measured orientation, and the prediction is ``p_pred + R(q_pred) l``. A head turn swings the headset
on the lever ``l``; the pivot moves with the walk, which is smoother.

Orientation: the nominal state is a unit quaternion ``q`` (scalar last) plus a world-frame angular velocity ``w``
(rad/s) and angular acceleration (rad/s^2) following the same kind of model per world axis. The filter works on the
rotation vector of the error ``r = log(z * q_pred^-1)`` (radians, shortest rotation, so ``z`` and ``-z`` give the
same ``r``: no sign-flip resets), folds the corrected rotation back into ``q`` after every update (an error-state,
"multiplicative" Kalman filter) and predicts ``q(t + h) = exp(w_v(h) w + w_a(h) alpha) * q``. The covariance
transport of the error-state reset is second order in the correction and neglected.

Head motion is not isotropic: turning about the vertical (world +y) is large and sustained, tilting (pitch/roll
about the horizontal axes) small and quickly reversed; walking is horizontal, head bob vertical. So the world y
axis and the x/z axes each have their own :class:`AxisModel` (the HoloLens/Unity frame: +y up).

Both filters use F and Q built from each sample's actual time step. A time step longer than ``gap_reset_s`` resets
the filter to the new measurement (no stale velocity survives a long gap). A position innovation longer than
``jump_m`` (a tracking relocalisation: the HoloLens can move its frame by metres between two samples) or an
orientation innovation above ``jump_rad`` moves the estimate onto the measurement, keeping velocity and covariance.

Parameters were fitted on the HoloLens traces with leave-one-trace-out cross-validation (benchmarks/tune_kalman.py
for the motion models and the lever, benchmarks/fit_adaptive_kalman.py for the noise adaptation; docs/predictors.md).
The per-sample path is plain float arithmetic (no numpy), cheap enough to run once per pose in the live server;
predictor/kalman_batch.py runs the same filter for many parameter sets at once, for the fits.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from predictor import quaternion as quat
from predictor.base import Predictor
from predictor.noise_adaptation import InnovationNoiseTracker, NoiseAdaptation
from predictor.pose import Pose
from predictor.quaternion_floats import (
    Quat,
    as_floats,
    conjugate,
    exp_rotvec,
    log_shortest,
    multiply,
    normalise,
    normalise_or_none,
    rotate,
)
from predictor.singer_covariance import SingerCovariance, q_key
from predictor.singer_model import SingerModel

#: which axis is vertical in the HoloLens/Unity frame (+y up); the others are horizontal
VERTICAL_AXIS = 1


@dataclass(frozen=True)
class AxisModel:
    """Motion and noise parameters of a group of axes, with units (value units: m for position, rad for orientation).

    Attributes:
        velocity_tau_s: rate damping time constant (s; ``inf``: undamped).
        accel_tau_s: acceleration time constant (s).
        jerk_psd: white jerk power spectral density (units^2 / s^5).
        measurement_std: measurement noise per axis (units).
        rate_var0: prior variance of the rate after a reset ((units/s)^2).
        accel_var0: prior variance of the acceleration after a reset ((units/s^2)^2).
    """

    velocity_tau_s: float
    accel_tau_s: float
    jerk_psd: float
    measurement_std: float
    rate_var0: float
    accel_var0: float

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and value > 0 and not math.isnan(value)):
                raise ValueError(f"AxisModel.{name} must be a number > 0 (or inf for a time constant), got {value!r}")
        for name in ("jerk_psd", "measurement_std", "rate_var0", "accel_var0"):
            if math.isinf(getattr(self, name)):
                raise ValueError(f"AxisModel.{name} must be finite, got inf")

    def model(self) -> SingerModel:
        return SingerModel(self.accel_tau_s, self.jerk_psd, self.velocity_tau_s)

    def covariance(self) -> SingerCovariance:
        return SingerCovariance(self.model(), self.measurement_std**2, self.rate_var0, self.accel_var0)


@dataclass(frozen=True)
class KalmanParams:
    """Every tunable of :class:`KalmanPredictor`. Defaults: fitted by leave-one-trace-out cross-validation.

    Attributes:
        pos_horizontal, pos_vertical: position models of the x/z axes and the y axis (metres).
        rot_horizontal, rot_vertical: orientation models about the x/z axes and the y axis (radians).
        gap_reset_s: a time step longer than this resets the filter (s).
        jump_m: a position innovation longer than this is a tracking relocalisation (m).
        jump_rad: an orientation innovation larger than this is a relocalisation (rad).
        max_horizon_s: predictions further than this past the last measurement are held at this horizon (s).
        pivot_to_device_m: where the tracked point (the headset) sits relative to the point the head turns about
            (the neck pivot), in the head frame (m; HoloLens/Unity axes: +x right, +y up, +z forward). The
            position filter tracks the pivot, ``pivot = p - R(q) pivot_to_device_m``, and the predicted position
            is ``pivot_pred + R(q_pred) pivot_to_device_m``: turning the head swings the headset on this lever.
            ``(0, 0, 0)`` filters the headset position itself.
        pos_noise, rot_noise: how each filter adapts its measurement noise (the groups' ``measurement_std`` is
            the starting point) to the session's own innovations (:mod:`predictor.noise_adaptation`); ``None``:
            fixed at ``measurement_std``.
    """

    pos_horizontal: AxisModel = AxisModel(1.5, 0.2, 40.0, 1.0e-3, 1.0, 100.0)
    pos_vertical: AxisModel = AxisModel(0.2, 0.0025, 6.337e6, 1.0e-3, 1.0, 100.0)
    rot_horizontal: AxisModel = AxisModel(0.12, 0.005, 1.296e5, 1.0e-4, 10.0, 1000.0)
    rot_vertical: AxisModel = AxisModel(0.7, 0.0025, 1.28e6, 1.0e-4, 10.0, 1000.0)
    gap_reset_s: float = 0.25
    jump_m: float = 0.5
    jump_rad: float = 0.5
    max_horizon_s: float = 0.5
    pivot_to_device_m: tuple[float, float, float] = (0.0, -0.015, 0.08)
    pos_noise: NoiseAdaptation | None = NoiseAdaptation(-0.3, -0.3, window_s=0.25, rate_per_s=10.0)
    rot_noise: NoiseAdaptation | None = NoiseAdaptation(-0.1, -0.1, window_s=0.5, rate_per_s=3.0)

    def __post_init__(self) -> None:
        for name in ("gap_reset_s", "jump_m", "jump_rad", "max_horizon_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and value > 0 and math.isfinite(value)):
                raise ValueError(f"KalmanParams.{name} must be a finite number > 0, got {value!r}")
        lever = self.pivot_to_device_m
        if not (
            isinstance(lever, tuple)
            and len(lever) == 3
            and all(isinstance(c, int | float) and math.isfinite(c) for c in lever)
        ):
            raise ValueError(f"KalmanParams.pivot_to_device_m must be a tuple of 3 finite numbers (m), got {lever!r}")


@dataclass
class _Motion:
    """Rate and acceleration of three axes, as plain floats."""

    rate: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    accel: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


class KalmanPredictor(Predictor):
    """Damped-Singer Kalman filter on position and an error-state one on the unit-quaternion orientation.

    Online: :meth:`update` with each measurement (time order; ``orientation_xyzw`` scalar last, either sign),
    :meth:`predict` for any time at or after the last one. :meth:`predict_trace_lats` runs the same filter over a
    whole trace and returns every prediction at once (the evaluation's fast path; the same numbers).
    """

    name = "kalman"

    def __init__(self, params: KalmanParams | None = None) -> None:
        self.params = params if params is not None else KalmanParams()
        p = self.params
        self._models = (
            p.pos_horizontal.model(),
            p.pos_vertical.model(),
            p.rot_horizontal.model(),
            p.rot_vertical.model(),
        )
        self._covs = (
            p.pos_horizontal.covariance(),
            p.pos_vertical.covariance(),
            p.rot_horizontal.covariance(),
            p.rot_vertical.covariance(),
        )
        self._noise = tuple(
            InnovationNoiseTracker(cfg, self._covs[i], self._covs[i + 1], VERTICAL_AXIS) if cfg is not None else None
            for cfg, i in ((p.pos_noise, 0), (p.rot_noise, 2))
        )
        self.reset()

    # ------------------------------------------------------------------ online interface
    def reset(self) -> None:
        """Forget everything: a new session (the measurement noise starts again from the fitted one)."""
        for tracker in self._noise:
            if tracker is not None:
                tracker.reset()
        self._restart()

    def _restart(self) -> None:
        """Reset the filters after a gap; what was learnt about the measurement noise stays."""
        for tracker in self._noise:
            if tracker is not None:
                tracker.restart()
        self._t_s: float | None = None
        self._p = [0.0, 0.0, 0.0]
        self._pos = _Motion()
        self._q: Quat = (0.0, 0.0, 0.0, 1.0)
        self._rot = _Motion()  # world-frame angular velocity (rad/s) and acceleration (rad/s^2)
        for cov in self._covs:
            cov.reset()

    def update(self, t_s: float, position_m: np.ndarray, orientation_xyzw: np.ndarray) -> None:
        z_p = as_floats(position_m)
        q = as_floats(orientation_xyzw)
        z_q = normalise_or_none(q)
        if z_q is None or not (math.isfinite(z_p[0] + z_p[1] + z_p[2]) and math.isfinite(t_s)):
            raise ValueError(
                f"KalmanPredictor.update: non-finite or zero measurement at t_s={t_s!r}: "
                f"position_m={position_m!r}, orientation_xyzw={orientation_xyzw!r}"
            )
        t_s = float(t_s)
        if self._t_s is not None and t_s < self._t_s:
            raise ValueError(
                f"KalmanPredictor.update: measurement at t_s={t_s} is older than the last one ({self._t_s}); "
                "measurements must come in time order"
            )
        lever = rotate(z_q, self.params.pivot_to_device_m)
        z_pivot = [z_p[0] - lever[0], z_p[1] - lever[1], z_p[2] - lever[2]]
        if self._t_s is None or t_s - self._t_s > self.params.gap_reset_s:
            self._restart()
            self._t_s = t_s
            self._p = z_pivot
            self._q = z_q
            return
        dt = t_s - self._t_s
        self._t_s = t_s
        key = q_key(dt)
        self._step_position(dt, key, z_pivot)
        self._step_orientation(dt, key, z_q)

    def predict(self, t_s: float) -> Pose:
        if self._t_s is None:
            raise RuntimeError("KalmanPredictor.predict called before any update")
        h = min(max(t_s - self._t_s, 0.0), self.params.max_horizon_s)
        m = self._models
        hv, ha = m[0].displacement_weights(h)
        vv, va = m[1].displacement_weights(h)
        p, r, a = self._p, self._pos.rate, self._pos.accel
        pivot = (p[0] + hv * r[0] + ha * a[0], p[1] + vv * r[1] + va * a[1], p[2] + hv * r[2] + ha * a[2])
        hv, ha = m[2].displacement_weights(h)
        vv, va = m[3].displacement_weights(h)
        r, a = self._rot.rate, self._rot.accel
        turn = (hv * r[0] + ha * a[0], vv * r[1] + va * a[1], hv * r[2] + ha * a[2])
        q = normalise(multiply(exp_rotvec(turn), self._q))
        lever = rotate(q, self.params.pivot_to_device_m)
        pos = np.array((pivot[0] + lever[0], pivot[1] + lever[1], pivot[2] + lever[2]))
        return Pose(t_s, pos, np.array(q))

    # ------------------------------------------------------------------ filter steps
    def _step_position(self, dt: float, key: float, z: list[float]) -> None:
        ch, cv = self._covs[0], self._covs[1]
        fh = ch.predict(dt, key)
        fv = cv.predict(dt, key)
        p, rate, acc = self._p, self._pos.rate, self._pos.accel
        r = [0.0, 0.0, 0.0]
        for i in range(3):
            f01, f02, f11, f12, f22 = fv if i == VERTICAL_AXIS else fh
            p[i] += f01 * rate[i] + f02 * acc[i]
            rate[i] = f11 * rate[i] + f12 * acc[i]
            acc[i] *= f22
            r[i] = z[i] - p[i]
        if r[0] * r[0] + r[1] * r[1] + r[2] * r[2] > self.params.jump_m**2:
            self._p = list(z)  # relocalisation: re-anchor on the measurement, keep the motion
            if self._noise[0] is not None:
                self._noise[0].restart()
            return
        kh = ch.update()
        kv = cv.update()
        for i in range(3):
            k0, k1, k2 = kv if i == VERTICAL_AXIS else kh
            p[i] += k0 * r[i]
            rate[i] += k1 * r[i]
            acc[i] += k2 * r[i]
        if self._noise[0] is not None:
            self._noise[0].step(r, dt)

    def _step_orientation(self, dt: float, key: float, z: Quat) -> None:
        ch, cv = self._covs[2], self._covs[3]
        fh = ch.predict(dt, key)
        fv = cv.predict(dt, key)
        rate, acc = self._rot.rate, self._rot.accel
        turn = [0.0, 0.0, 0.0]
        for i in range(3):
            f01, f02, f11, f12, f22 = fv if i == VERTICAL_AXIS else fh
            turn[i] = f01 * rate[i] + f02 * acc[i]
            rate[i] = f11 * rate[i] + f12 * acc[i]
            acc[i] *= f22
        q_pred = multiply(exp_rotvec(turn), self._q)
        r = log_shortest(multiply(z, conjugate(q_pred)))
        if r[0] * r[0] + r[1] * r[1] + r[2] * r[2] > self.params.jump_rad**2:
            self._q = z
            if self._noise[1] is not None:
                self._noise[1].restart()
            return
        kh = ch.update()
        kv = cv.update()
        d = [0.0, 0.0, 0.0]
        for i in range(3):
            k0, k1, k2 = kv if i == VERTICAL_AXIS else kh
            d[i] = k0 * r[i]
            rate[i] += k1 * r[i]
            acc[i] += k2 * r[i]
        self._q = normalise(multiply(exp_rotvec(d), q_pred))
        if self._noise[1] is not None:
            self._noise[1].step(r, dt)

    # ------------------------------------------------------------------ batch
    def predict_trace(self, trace, lat_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The predictions made at every sample ``k`` of ``trace`` (samples ``0..k`` only) for ``t_k + lat_s``:
        positions (N, 3) in metres and unit quaternions (N, 4) scalar last; the numbers of the online path."""
        return self.predict_trace_lats(trace, [lat_s])[0]

    def predict_trace_lats(self, trace, lats_s: Sequence[float]) -> list[tuple[np.ndarray, np.ndarray]]:
        """:meth:`predict_trace` for several look-ahead times (seconds) from one pass of the filter.

        ``trace`` has ``t_s`` (N,), ``position_m`` (N, 3), ``orientation_xyzw`` (N, 4, scalar last). The filter
        starts from a reset and is left holding the state after the last sample."""
        states = self.filter_states(trace)
        return [self.predict_from_states(states, lat) for lat in lats_s]

    def filter_states(self, trace) -> dict[str, np.ndarray]:
        """The filter's state after each sample of ``trace`` (from a reset): ``pos`` (the pivot's, see
        ``KalmanParams.pivot_to_device_m``), ``vel``, ``acc`` (N, 3),
        ``q_xyzw`` (N, 4), ``w`` and ``alpha`` (N, 3), for :meth:`predict_from_states`."""
        t = np.asarray(trace.t_s, dtype=float)
        p = np.asarray(trace.position_m, dtype=float)
        q = np.asarray(trace.orientation_xyzw, dtype=float)
        n = len(t)
        out = np.empty((n, 19))
        self.reset()
        tl, pl, ql = t.tolist(), p.tolist(), q.tolist()
        for k in range(n):
            self.update(tl[k], pl[k], ql[k])
            row = out[k]
            row[0:3] = self._p
            row[3:6] = self._pos.rate
            row[6:9] = self._pos.accel
            row[9:13] = self._q
            row[13:16] = self._rot.rate
            row[16:19] = self._rot.accel
        return {
            "pos": out[:, 0:3],
            "vel": out[:, 3:6],
            "acc": out[:, 6:9],
            "q_xyzw": out[:, 9:13],
            "w": out[:, 13:16],
            "alpha": out[:, 16:19],
        }

    def _weights(self, h: float, first: int) -> tuple[np.ndarray, np.ndarray]:
        hv, ha = self._models[first].displacement_weights(h)
        vv, va = self._models[first + 1].displacement_weights(h)
        wv = np.array([hv, hv, hv])
        wa = np.array([ha, ha, ha])
        wv[VERTICAL_AXIS], wa[VERTICAL_AXIS] = vv, va
        return wv, wa

    def predict_from_states(self, states: dict[str, np.ndarray], lat_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised :meth:`predict` at ``lat_s`` seconds after each state of :meth:`filter_states`."""
        h = min(max(lat_s, 0.0), self.params.max_horizon_s)
        wv, wa = self._weights(h, 0)
        pos = states["pos"] + wv * states["vel"] + wa * states["acc"]
        wv, wa = self._weights(h, 2)
        dq = quat.exp_rotvec(wv * states["w"] + wa * states["alpha"])
        q = quat.normalise(quat.multiply(dq, states["q_xyzw"]))
        return pos + quat.rotate(q, np.array(self.params.pivot_to_device_m)), q
