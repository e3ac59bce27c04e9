"""``kalman``'s position or orientation filter for many candidate parameter sets at once: the parameter fits' engine.

A fit scores hundreds of parameter sets on every recording. :class:`KalmanPredictor` runs one set per pass in plain
float arithmetic; :class:`BatchFilter` runs the same filter, noise adaptation included, for ``B`` candidates at once
on arrays ``(B, 3 axes)``: the same operations in the same order, so each candidate gets the numbers of
``KalmanPredictor`` with its parameters (tests/predictor/test_kalman_batch.py checks the states after every sample
and the predictions). Quaternions are scalar last ``(x, y, z, w)``; positions in metres, rotations in radians.

    cands = [FilterCandidate.of(params, orientation=True) for params in candidates]
    preds = batch_predictions(cands, trace, base_params, orientation=True, lats_s=(0.02, 0.06))
    # preds[j]: (N, B, 4) quaternions predicted lats_s[j] ahead at every sample, one column per candidate

A batch shares the limits (``gap_reset_s``, ``jump_m``/``jump_rad``, ``max_horizon_s``) of one ``KalmanParams``;
the candidates differ in their two axis groups' models and measurement noise and in their noise adaptation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from predictor import quaternion as quat
from predictor.kalman import VERTICAL_AXIS, AxisModel, KalmanParams, KalmanPredictor
from predictor.noise_adaptation import NoiseAdaptation
from predictor.singer_covariance import q_key
from predictor.singer_model import SingerModel

#: the axes of one group, as indices into (x, y, z): each axis takes its group's column (horizontal 0, vertical 1)
_GROUP_OF_AXIS = [1 if i == VERTICAL_AXIS else 0 for i in range(3)]
_HORIZONTAL = [i for i in range(3) if i != VERTICAL_AXIS]
#: F and Q entries per (model, time step), shared by every batch: a fit's candidates repeat the models of the groups
#: it holds, and a recording's time steps repeat (clock ticks); cleared when it holds this many
_MEMO_SIZE = 1 << 20
_F_MEMO: dict[tuple[SingerModel, float], tuple] = {}
_Q_MEMO: dict[tuple[SingerModel, float], tuple] = {}


def _memo(memo: dict, model: SingerModel, dt: float, compute) -> tuple:
    key = (model, dt)
    value = memo.get(key)
    if value is None:
        if len(memo) >= _MEMO_SIZE:
            memo.clear()
        value = memo[key] = compute(dt)
    return value


@dataclass(frozen=True)
class FilterCandidate:
    """One filter's parameters: the (horizontal, vertical) axis models and the noise adaptation (None: fixed)."""

    horizontal: AxisModel
    vertical: AxisModel
    noise: NoiseAdaptation | None

    @classmethod
    def of(cls, params: KalmanParams, orientation: bool) -> FilterCandidate:
        """The orientation (``orientation=True``) or position filter's parameters of ``params``."""
        if orientation:
            return cls(params.rot_horizontal, params.rot_vertical, params.rot_noise)
        return cls(params.pos_horizontal, params.pos_vertical, params.pos_noise)


class BatchFilter:
    """:class:`KalmanPredictor`'s position (``orientation=False``) or orientation filter, noise adaptation
    included, for the candidates ``cands`` at once. ``params`` gives the limits (gap reset, jump, horizon)."""

    def __init__(self, cands: Sequence[FilterCandidate], params: KalmanParams, orientation: bool) -> None:
        self.cands = list(cands)
        self.params = params
        self.orientation = orientation
        self.B = len(self.cands)
        self.models = [(c.horizontal.model(), c.vertical.model()) for c in self.cands]
        self.rvar0 = self._per_axis(lambda c: (c.horizontal.measurement_std**2, c.vertical.measurement_std**2))
        self.v0 = self._per_axis(lambda c: (c.horizontal.rate_var0, c.vertical.rate_var0))
        self.a0 = self._per_axis(lambda c: (c.horizontal.accel_var0, c.vertical.accel_var0))
        self.adapt = np.array([c.noise is not None for c in self.cands])
        neutral = NoiseAdaptation(0.0, 0.0)
        ns = [c.noise or neutral for c in self.cands]
        self.target = np.array([[n.target_horizontal, n.target_vertical] for n in ns])  # (B, 2): groups h, v
        self.window = np.array([n.window_s for n in ns])
        self.rate = np.array([n.rate_per_s for n in ns])
        g0 = self.rvar0[:, [_HORIZONTAL[0], VERTICAL_AXIS]]  # (B, 2): the groups' prior variances
        self.lo = g0 * np.array([n.min_factor**2 for n in ns])[:, None]
        self.hi = g0 * np.array([n.max_factor**2 for n in ns])[:, None]
        self._f: dict[float, tuple] = {}
        self._q: dict[float, tuple] = {}

    def _per_axis(self, pair) -> np.ndarray:
        """(B, 3): a (horizontal, vertical) value per candidate, spread over the axes."""
        return np.array([pair(c) for c in self.cands], dtype=float).reshape(-1, 2)[:, _GROUP_OF_AXIS]

    def _fq(self, dt: float) -> tuple[tuple, tuple]:
        """F's five entries and Q's six, each (B, 3), for a step of ``dt`` seconds (Q at :func:`q_key`'s step)."""
        f = self._f.get(dt)
        if f is None:
            a = np.array(
                [(_memo(_F_MEMO, h, dt, h.transition), _memo(_F_MEMO, v, dt, v.transition)) for h, v in self.models]
            )[:, _GROUP_OF_AXIS, :]
            f = self._f[dt] = tuple(np.ascontiguousarray(a[:, :, i]) for i in range(5))
        key = q_key(dt)
        q = self._q.get(key)
        if q is None:
            a = np.array(
                [
                    (_memo(_Q_MEMO, h, key, h.process_noise), _memo(_Q_MEMO, v, key, v.process_noise))
                    for h, v in self.models
                ]
            )[:, _GROUP_OF_AXIS, :]
            q = self._q[key] = tuple(np.ascontiguousarray(a[:, :, i]) for i in range(6))
        return f, q

    def run(self, t_s: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The states after each sample, from a reset: ``(N, B, 3 axes, 3 [value, rate, accel])`` and the
        orientation ``(N, B, 4)`` (zeros for the position filter). ``z``: the measured quaternions ``(N, 4)`` (any
        norm, either sign), or the pivot positions ``(N, B, 3)`` m (one per candidate lever) or ``(N, 3)``."""
        n, B = len(t_s), self.B
        manifold = self.orientation
        s = np.zeros((B, 3))
        rate = np.zeros((B, 3))
        acc = np.zeros((B, 3))
        p00 = p01 = p02 = p11 = p12 = p22 = np.zeros((B, 3))
        q = np.zeros((B, 4))
        xs = np.zeros((n, B, 3, 3))
        qs = np.zeros((n, B, 4))
        rvar = self.rvar0.copy()
        c0 = np.zeros((B, 2))  # the noise adaptation's innovation moments per group (h, v)
        c1 = np.zeros((B, 2))
        prev = np.zeros((B, 3))
        has_prev = np.zeros(B, dtype=bool)
        adapt_any = bool(self.adapt.any())
        conj = np.array([-1.0, -1.0, -1.0, 1.0])
        tp = None
        gap = self.params.gap_reset_s
        jump2 = (self.params.jump_rad if manifold else self.params.jump_m) ** 2
        h0, h1, iv = _HORIZONTAL[0], _HORIZONTAL[1], VERTICAL_AXIS
        for k in range(n):
            zk = z[k]
            if tp is None or t_s[k] - tp > gap:  # the first sample, or a gap: restart on the measurement
                has_prev = np.zeros(B, dtype=bool)
                rate = np.zeros((B, 3))
                acc = np.zeros((B, 3))
                p00, p01, p02, p11, p12, p22 = (
                    rvar.copy(),
                    0.0 * rvar,
                    0.0 * rvar,
                    self.v0.copy(),
                    0.0 * rvar,
                    self.a0.copy(),
                )
                if manifold:
                    s = np.zeros((B, 3))
                    q = np.broadcast_to(zk / np.linalg.norm(zk), (B, 4)).copy()
                else:
                    s = np.broadcast_to(np.asarray(zk, dtype=float), (B, 3)).copy()
            else:
                dt = t_s[k] - tp
                (f01, f02, f11, f12, f22), (q00, q01, q02, q11, q12, q22) = self._fq(dt)
                # P <- F P F^T + Q (SingerCovariance.predict)
                a00 = p00 + f01 * p01 + f02 * p02
                a01 = p01 + f01 * p11 + f02 * p12
                a02 = p02 + f01 * p12 + f02 * p22
                a11 = f11 * p11 + f12 * p12
                a12 = f11 * p12 + f12 * p22
                a22 = f22 * p22
                n00 = a00 + f01 * a01 + f02 * a02 + q00
                n01 = f11 * a01 + f12 * a02 + q01
                n02 = f22 * a02 + q02
                n11 = f11 * a11 + f12 * a12 + q11
                n12 = f22 * a12 + q12
                n22 = f22 * a22 + q22
                moved = f01 * rate + f02 * acc
                rate_p = f11 * rate + f12 * acc
                acc_p = f22 * acc
                if manifold:
                    q_pred = quat.multiply(quat.exp_rotvec(moved), q)
                    resid = quat.log_shortest(quat.multiply(np.broadcast_to(zk, (B, 4)), q_pred * conj))
                else:
                    value = s + moved
                    resid = zk - value
                jump = np.einsum("bi,bi->b", resid, resid) > jump2
                # measurement update (SingerCovariance.update)
                S = n00 + rvar
                k0, k1, k2 = n00 / S, n01 / S, n02 / S
                u00 = n00 - k0 * n00
                u01 = n01 - k0 * n01
                u02 = n02 - k0 * n02
                u11 = n11 - k1 * n01
                u12 = n12 - k1 * n02
                u22 = n22 - k2 * n02
                new_rate = rate_p + k1 * resid
                new_acc = acc_p + k2 * resid
                if manifold:
                    qc = quat.multiply(quat.exp_rotvec(k0 * resid), q_pred)
                    qc /= np.linalg.norm(qc, axis=1, keepdims=True)
                else:
                    new_s = value + k0 * resid
                any_jump = bool(jump.any())
                if any_jump:  # a relocalisation: onto the measurement, keeping the motion and the predicted P
                    jb = jump[:, None]
                    p00, p01, p02 = np.where(jb, n00, u00), np.where(jb, n01, u01), np.where(jb, n02, u02)
                    p11, p12, p22 = np.where(jb, n11, u11), np.where(jb, n12, u12), np.where(jb, n22, u22)
                    rate = np.where(jb, rate_p, new_rate)
                    acc = np.where(jb, acc_p, new_acc)
                    if manifold:
                        q = np.where(jb, zk / np.linalg.norm(zk), qc)
                    else:
                        s = np.where(jb, zk, new_s)
                else:
                    p00, p01, p02, p11, p12, p22 = u00, u01, u02, u11, u12, u22
                    rate, acc = new_rate, new_acc
                    if manifold:
                        q = qc
                    else:
                        s = new_s
                if adapt_any:  # InnovationNoiseTracker.step, for the candidates that updated
                    step = has_prev & ~jump if any_jump else has_prev
                    if step.any():
                        w = np.minimum(1.0, dt / self.window)[:, None]
                        r2 = resid * resid + prev * prev
                        sq = np.stack([0.5 * (r2[:, h0] + r2[:, h1]), 0.5 * r2[:, iv]], 1)
                        pr = np.stack(
                            [resid[:, h0] * prev[:, h0] + resid[:, h1] * prev[:, h1], resid[:, iv] * prev[:, iv]], 1
                        )
                        sb = step[:, None]
                        c0 = np.where(sb, c0 + w * (sq - c0), c0)
                        c1 = np.where(sb, c1 + w * (pr - c1), c1)
                        ok = sb & (c0 > 0.0)
                        ratio = c1 / np.where(ok, c0, 1.0)
                        gv = rvar[:, [h0, iv]]
                        nv = np.clip(gv * np.exp((self.rate * dt)[:, None] * (self.target - ratio)), self.lo, self.hi)
                        rvar = np.where(ok, nv, gv)[:, _GROUP_OF_AXIS]
                    # the previous innovation: kept where the filter updated, forgotten where it jumped
                    prev = resid
                    has_prev = self.adapt & ~jump if any_jump else self.adapt
            tp = t_s[k]
            xk = xs[k]
            xk[:, :, 0] = s
            xk[:, :, 1] = rate
            xk[:, :, 2] = acc
            qs[k] = q
        return xs, qs

    def predictions(self, xs: np.ndarray, qs: np.ndarray, lat_s: float) -> np.ndarray:
        """From :meth:`run`'s states: ``(N, B, 3)`` values (the pivot's positions, m) or ``(N, B, 4)`` unit
        quaternions predicted ``lat_s`` seconds ahead (held at ``max_horizon_s``)."""
        h = min(max(lat_s, 0.0), self.params.max_horizon_s)
        w = np.array([(hm.displacement_weights(h), vm.displacement_weights(h)) for hm, vm in self.models])
        w = w[:, _GROUP_OF_AXIS, :]
        d = w[None, :, :, 0] * xs[..., 1] + w[None, :, :, 1] * xs[..., 2]
        if self.orientation:
            out = quat.multiply(quat.exp_rotvec(d), qs)
            return out / np.linalg.norm(out, axis=-1, keepdims=True)
        return xs[..., 0] + d


def batch_predictions(
    cands: Sequence[FilterCandidate],
    trace,
    params: KalmanParams,
    orientation: bool,
    lats_s: Sequence[float],
    levers_m: Sequence[tuple[float, float, float]] | None = None,
    q_pred: Sequence[np.ndarray] | None = None,
) -> list[np.ndarray]:
    """Per LAT of ``lats_s`` (s), every candidate's predictions on ``trace`` (``t_s``, ``position_m``,
    ``orientation_xyzw``): ``(N, B, 4)`` unit quaternions, or ``(N, B, 3)`` positions (m).

    Position: each candidate's filter tracks the pivot of its lever ``levers_m[b]`` (head frame, m; default
    ``params.pivot_to_device_m``), and the lever is swung by the predicted orientations ``q_pred[j]`` ``(N, 4)``
    as in :class:`KalmanPredictor`; without ``q_pred``, those of ``KalmanPredictor(params)``."""
    bf = BatchFilter(cands, params, orientation)
    if orientation:
        xs, qs = bf.run(trace.t_s, trace.orientation_xyzw)
        return [bf.predictions(xs, qs, lat) for lat in lats_s]
    if q_pred is None:
        q_pred = [q for _, q in KalmanPredictor(params).predict_trace_lats(trace, lats_s)]
    lev = np.array(levers_m if levers_m is not None else [params.pivot_to_device_m] * len(cands), dtype=float)
    q_meas = trace.orientation_xyzw / np.linalg.norm(trace.orientation_xyzw, axis=1, keepdims=True)
    z = trace.position_m[:, None, :] - np.stack([quat.rotate(q_meas, lv) for lv in lev], axis=1)
    xs, qs = bf.run(trace.t_s, z)
    out = []
    for lat, q in zip(lats_s, q_pred, strict=True):
        swing = np.stack([quat.rotate(q, lv) for lv in lev], axis=1)
        out.append(bf.predictions(xs, qs, lat) + swing)
    return out
