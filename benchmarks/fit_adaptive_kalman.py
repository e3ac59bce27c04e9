"""Fit ``kalman`` (with its online measurement-noise adaptation) on one headset's recordings and check it on the
other's: the cross-validation table of issue 14.

    .venv/bin/python -m benchmarks.fit_adaptive_kalman [--hololens DIR] [--eyenavgs DIR] [--only ...] [--quick]
        [--save DIR] [--load DIR...]

(on the shared 2-core box, load average 4-17: the HoloLens fit 3 min, the Quest fit with its 11 folds 48 min;
``--only hololens --save D`` and ``--only quest louo --save D`` can run side by side, then ``--load D`` prints the
table from the saved fits in a few minutes.)

What a fit chooses: the neck lever ``pivot_to_device_m`` (up and forward); per group of axes (position x/z,
position y, orientation about x/z, orientation about y) ``velocity_tau_s``, ``accel_tau_s`` and the jerk level;
per filter the two target lag-1 correlations of its innovations that the noise adaptation steers to, and the
adaptation's window and rate (predictor/noise_adaptation.py). Not fitted: the priors of the measurement noise (1 mm,
0.1 mrad: where every session starts, and the floor) and the physical limits (gap reset, jumps, horizon).

How: coordinate descent, one group after another, each on a grid (moved outwards, within bounds, when its best value
is on an edge); every candidate of a grid runs through a numpy copy of the production filter vectorised over
candidates (checked against predictor/kalman.py first, to 1e-14), online protocol, LAT 20-100 ms. A candidate's
score on a set of recordings is the mean over LATs of its MAE divided by ``cv``'s on the same recordings (position
for the lever and the position groups, geodesic angle for the orientation groups).

Rows of the table (each scored with the production predictor, online protocol, geodesic angle):

- ``HoloLens -> Quest``: fitted on the 10 HoloLens traces only (the motion model and lever are issue 7's fit on
  them, benchmarks/tune_kalman.py; the adaptation is fitted here), scored on the 33 Quest Pro recordings;
- ``Quest -> HoloLens``: everything fitted on the 33 Quest recordings, scored on the HoloLens traces;
- ``Quest, leave one user out``: 11 folds; each user's three recordings (berlin, room, truck) scored with what was
  fitted on the other 10 users' 30 (every candidate runs once on every recording; each fold picks its own from the
  others, the other groups held at the all-user fit, as tune_kalman does);
- the issue 7 filter (no adaptation) and ``cv`` for reference, and the shipped default (``KalmanParams()``).

Nothing is fitted per recording: the adaptation runs online inside each session, from the same starting point.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import re
import time
import warnings
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from predictor.cv import ConstantVelocityPredictor
from predictor.evaluation.evaluate import scored_truth
from predictor.kalman import VERTICAL_AXIS, AxisModel, KalmanParams, KalmanPredictor
from predictor.noise_adaptation import NoiseAdaptation
from predictor.quaternion import multiply as _qmul
from predictor.quaternion import rotate
from predictor.singer_covariance import q_key
from predictor.traces.loader import load_traces
from predictor.traces.types import Trace

LATS_S = (0.02, 0.04, 0.06, 0.08, 0.10)
SHARED = Path(__file__).resolve().parents[2] / "shared" / "traces"
LEVER = "pivot_to_device_m"
#: what a fit searches, in order (coordinate descent): the lever, the motion model of each group of axes
#: (velocity_tau_s, accel_tau_s, acceleration level), the two target correlations of each filter's adaptation
#: jointly, and its window and rate
GROUPS = (
    LEVER,
    "pos_horizontal",
    "pos_vertical",
    "pos_targets",
    "pos_noise",
    "rot_horizontal",
    "rot_vertical",
    "rot_targets",
    "rot_noise",
)
#: the adaptation alone (motion models and lever held at the starting point)
ADAPTATION_GROUPS = ("pos_targets", "pos_noise", "rot_targets", "rot_noise")

#: per axis group: velocity_tau_s (s), accel_tau_s (s), stationary acceleration level (units/s^2)
MOTION_GRIDS = {
    "pos_horizontal": ([0.7, 1.0, 1.5, 2.0], [0.1, 0.2, 0.3], [1.5, 2.0, 3.0, 4.5]),
    "pos_vertical": ([0.15, 0.2, 0.3], [0.0025, 0.005, 0.01], [23.0, 45.0, 63.0, 89.0]),
    "rot_horizontal": ([0.08, 0.1, 0.12, 0.15], [0.0025, 0.005], [12.0, 18.0, 27.0, 40.0]),
    "rot_vertical": ([0.5, 0.7, 1.0], [0.00125, 0.0025], [20.0, 28.0, 40.0, 57.0]),
}
#: per filter: target lag-1 correlations of the horizontal and of the vertical group
TARGET_GRIDS = {
    "pos_targets": ([-0.1, 0.0, 0.1, 0.2, 0.3, 0.4], [-0.1, 0.0, 0.1, 0.2, 0.3, 0.4]),
    "rot_targets": ([-0.2, -0.1, 0.0, 0.1, 0.2, 0.3], [-0.4, -0.3, -0.2, -0.1, 0.0, 0.1]),
}
#: per filter: the adaptation's window_s (s) and rate_per_s (1/s)
NOISE_GRID = ([0.25, 0.5, 1.0, 2.0], [1.0, 3.0, 10.0])
#: lever candidates (m, head frame: x right, y up, z forward): forward x up components
LEVER_GRID = [(0.0, up, fw) for fw in (0.0, 0.04, 0.06, 0.08, 0.1, 0.12) for up in (-0.03, -0.015, 0.0, 0.015)]
#: the starting point of every fit: issue 7's HoloLens fit with the adaptation switched on at neutral targets
START = KalmanParams(
    pos_noise=NoiseAdaptation(0.1, 0.1, window_s=1.0, rate_per_s=3.0),
    rot_noise=NoiseAdaptation(0.0, -0.1, window_s=1.0, rate_per_s=3.0),
)


# ---------------------------------------------------------------------------------------------------- data
@dataclass
class Case:
    """One recording: its samples, per LAT which predictions are scored and against what, and cv's MAE."""

    trace: Trace
    headset: str
    user: str
    targets: list
    cv: np.ndarray  # (LAT, 2): position (m), angle (deg)

    @classmethod
    def of(cls, trace: Trace, headset: str) -> Case:
        targets = []
        for lat in LATS_S:
            k, p, q, _ = scored_truth("online", trace, lat)
            targets.append((k, p, q / np.linalg.norm(q, axis=1, keepdims=True)))
        m = re.search(r"user(\d+)", trace.name)
        case = cls(trace, headset, m.group(1) if m else trace.name, targets, np.zeros((len(LATS_S), 2)))
        case.cv = mae_of(case, ConstantVelocityPredictor().predict_trace_lats(trace, LATS_S))
        return case


def mae_of(case: Case, preds: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """(LAT, 2) MAE of position (m) and geodesic angle (deg) of per-LAT predictions (N, 3) / (N, 4)."""
    out = np.zeros((len(LATS_S), 2))
    for j, (k, p, q) in enumerate(case.targets):
        pp, pq = preds[j]
        out[j, 0] = np.linalg.norm(pp[k] - p, axis=1).mean()
        out[j, 1] = np.degrees(2 * np.arccos(np.minimum(1.0, np.abs(np.sum(pq[k] * q, axis=1))))).mean()
    return out


def production_maes(cases: list[Case], params: KalmanParams | None) -> np.ndarray:
    """(case, LAT, 2) MAE of the production KalmanPredictor (``None``: cv)."""
    out = []
    for c in cases:
        pred = KalmanPredictor(params) if params is not None else ConstantVelocityPredictor()
        out.append(mae_of(c, pred.predict_trace_lats(c.trace, LATS_S)))
    return np.array(out)


# ---------------------------------------------------------------------------------------------------- batch filter
# the production filter's own small-angle branches, so that the batch filter gives its numbers
def _qexp(rv: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(rv, axis=-1, keepdims=True)
    small = angle < 1e-6
    k = np.where(small, 0.5 - angle * angle / 48.0, np.sin(0.5 * angle) / np.where(small, 1.0, angle))
    return np.concatenate([k * rv, np.cos(0.5 * angle)], -1)


def _qlog(q: np.ndarray) -> np.ndarray:
    q = np.where(q[..., 3:4] < 0, -q, q)
    s = np.linalg.norm(q[..., :3], axis=-1, keepdims=True)
    big = s > 1e-12
    k = np.where(big, 2.0 * np.arctan2(s, q[..., 3:4]) / np.where(big, s, 1.0), 2.0)
    return q[..., :3] * k


@dataclass(frozen=True)
class Candidate:
    """One filter's parameters: (horizontal, vertical) AxisModels and its NoiseAdaptation (or None)."""

    horizontal: AxisModel
    vertical: AxisModel
    noise: NoiseAdaptation | None


#: F and Q of every (model, time step) met so far, shared by all batch filters (a group's search varies one group's
#: models; the others repeat, as do the time steps of a recording)
_F_CACHE: dict[tuple, tuple] = {}
_Q_CACHE: dict[tuple, tuple] = {}


def _transition(model, dt: float) -> tuple:
    key = (model, dt)
    f = _F_CACHE.get(key)
    if f is None:
        f = _F_CACHE[key] = model.transition(dt)
    return f


def _noise(model, dt_key: float) -> tuple:
    key = (model, dt_key)
    q = _Q_CACHE.get(key)
    if q is None:
        q = _Q_CACHE[key] = model.process_noise(dt_key)
    return q


class BatchFilter:
    """KalmanPredictor's position or orientation filter, noise adaptation included, for B candidates at once (the
    same operations in the same order, on arrays (B, 3 axes))."""

    def __init__(self, cands: list[Candidate], params: KalmanParams, manifold: bool) -> None:
        self.cands = cands
        self.params = params
        self.manifold = manifold
        self.B = len(cands)
        self.models = [(c.horizontal.model(), c.vertical.model()) for c in cands]

        def per_axis(attr):
            a = np.array([[getattr(c.horizontal, attr), getattr(c.vertical, attr)] for c in cands])
            return a[:, [0, 1, 0]]

        self.rvar0 = per_axis("measurement_std") ** 2
        self.v0 = per_axis("rate_var0")
        self.a0 = per_axis("accel_var0")
        self.adapt = np.array([c.noise is not None for c in cands])
        dummy = NoiseAdaptation(0.0, 0.0)
        ns = [c.noise or dummy for c in cands]
        self.target = np.array([[n.target_horizontal, n.target_vertical] for n in ns])  # (B, 2): groups h, v
        self.window = np.array([n.window_s for n in ns])
        self.rate = np.array([n.rate_per_s for n in ns])
        g0 = self.rvar0[:, [0, VERTICAL_AXIS]]  # (B, 2): the horizontal and vertical groups' prior variances
        self.lo = g0 * np.array([n.min_factor**2 for n in ns])[:, None]
        self.hi = g0 * np.array([n.max_factor**2 for n in ns])[:, None]
        self._f: dict[float, tuple] = {}
        self._q: dict[float, tuple] = {}

    def _fq(self, dt: float) -> tuple[tuple, tuple]:
        """F's five entries and Q's six, each (B, 3), for a step of ``dt``."""
        f = self._f.get(dt)
        if f is None:
            a = np.array([(_transition(h, dt), _transition(v, dt)) for h, v in self.models])[:, [0, 1, 0], :]
            f = self._f[dt] = tuple(np.ascontiguousarray(a[:, :, i]) for i in range(5))
        key = q_key(dt)
        q = self._q.get(key)
        if q is None:
            a = np.array([(_noise(h, key), _noise(v, key)) for h, v in self.models])[:, [0, 1, 0], :]
            q = self._q[key] = tuple(np.ascontiguousarray(a[:, :, i]) for i in range(6))
        return f, q

    def run(self, t: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States after each sample: (N, B, 3 axes, 3 [value, rate, accel]) and, for orientation, q (N, B, 4).
        ``z``: (N, 4) quaternions, or (N, B, 3) pivot positions (one per candidate lever)."""
        n, B = len(t), self.B
        manifold = self.manifold
        s = np.zeros((B, 3))
        rate = np.zeros((B, 3))
        acc = np.zeros((B, 3))
        p00 = p01 = p02 = p11 = p12 = p22 = np.zeros((B, 3))
        q = np.zeros((B, 4))
        xs = np.zeros((n, B, 3, 3))
        qs = np.zeros((n, B, 4))
        rvar = self.rvar0.copy()
        c0 = np.zeros((B, 2))
        c1 = np.zeros((B, 2))
        prev = np.zeros((B, 3))
        has_prev = np.zeros(B, dtype=bool)
        adapt_any = bool(self.adapt.any())
        conj = np.array([-1.0, -1.0, -1.0, 1.0])
        tp = None
        gap = self.params.gap_reset_s
        jump2 = (self.params.jump_rad if manifold else self.params.jump_m) ** 2
        hz = [i for i in range(3) if i != VERTICAL_AXIS]
        iv = VERTICAL_AXIS
        for k in range(n):
            zk = z[k]
            if tp is None or t[k] - tp > gap:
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
                    s = np.array(zk, dtype=float)
            else:
                dt = t[k] - tp
                (f01, f02, f11, f12, f22), (q00, q01, q02, q11, q12, q22) = self._fq(dt)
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
                    q_pred = _qmul(_qexp(moved), q)
                    resid = _qlog(_qmul(np.broadcast_to(zk, (B, 4)), q_pred * conj))
                    value = None
                else:
                    value = s + moved
                    resid = zk - value
                jump = np.einsum("bi,bi->b", resid, resid) > jump2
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
                    qc = _qmul(_qexp(k0 * resid), q_pred)
                    qc /= np.linalg.norm(qc, axis=1, keepdims=True)
                else:
                    new_s = value + k0 * resid
                any_jump = bool(jump.any())
                if any_jump:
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
                # noise adaptation (InnovationNoiseTracker.step), for the candidates that updated
                if adapt_any:
                    step = has_prev & ~jump if any_jump else has_prev
                    if step.any():
                        w = np.minimum(1.0, dt / self.window)[:, None]
                        r2 = resid * resid + prev * prev
                        sq = np.stack([0.5 * (r2[:, hz[0]] + r2[:, hz[1]]), 0.5 * r2[:, iv]], 1)
                        pr = np.stack(
                            [
                                resid[:, hz[0]] * prev[:, hz[0]] + resid[:, hz[1]] * prev[:, hz[1]],
                                resid[:, iv] * prev[:, iv],
                            ],
                            1,
                        )
                        sb = step[:, None]
                        c0 = np.where(sb, c0 + w * (sq - c0), c0)
                        c1 = np.where(sb, c1 + w * (pr - c1), c1)
                        ok = sb & (c0 > 0.0)
                        ratio = c1 / np.where(ok, c0, 1.0)
                        gv = rvar[:, [hz[0], iv]]
                        nv = np.clip(gv * np.exp((self.rate * dt)[:, None] * (self.target - ratio)), self.lo, self.hi)
                        rvar = np.where(ok, nv, gv)[:, [0, 1, 0]]
                    # the previous innovation: kept where the filter updated, forgotten where it jumped
                    prev = resid
                    has_prev = self.adapt & ~jump if any_jump else self.adapt
            tp = t[k]
            xk = xs[k]
            xk[:, :, 0] = s
            xk[:, :, 1] = rate
            xk[:, :, 2] = acc
            qs[k] = q
        return xs, qs

    def predictions(self, xs: np.ndarray, qs: np.ndarray, lat: float) -> np.ndarray:
        """(N, B, 3) positions or (N, B, 4) quaternions predicted ``lat`` s ahead."""
        h = min(lat, self.params.max_horizon_s)
        w = np.array([(hm.displacement_weights(h), vm.displacement_weights(h)) for hm, vm in self.models])[
            :, [0, 1, 0], :
        ]
        d = w[None, :, :, 0] * xs[..., 1] + w[None, :, :, 1] * xs[..., 2]
        if self.manifold:
            out = _qmul(_qexp(d), qs)
            return out / np.linalg.norm(out, axis=-1, keepdims=True)
        return xs[..., 0] + d


def batch_predictions(
    cands: list[Candidate], levers: list[tuple] | None, trace: Trace, params: KalmanParams, q_pred, manifold: bool
) -> list[np.ndarray]:
    """Per LAT, every candidate's predictions on ``trace``: (N, B, 4) quaternions or (N, B, 3) positions (the
    pivot filter, the lever ``levers[b]`` (default: params') swung by the production predictor's per-LAT
    orientations ``q_pred``)."""
    bf = BatchFilter(cands, params, manifold)
    if manifold:
        xs, qs = bf.run(trace.t_s, trace.orientation_xyzw)
        return [bf.predictions(xs, qs, lat) for lat in LATS_S]
    lev = np.array(levers if levers is not None else [params.pivot_to_device_m] * len(cands))  # (B, 3)
    q_meas = trace.orientation_xyzw / np.linalg.norm(trace.orientation_xyzw, axis=1, keepdims=True)
    z = trace.position_m[:, None, :] - np.stack([rotate(q_meas, lv) for lv in lev], axis=1)
    xs, qs = bf.run(trace.t_s, z)
    out = []
    for lat, q in zip(LATS_S, q_pred, strict=True):
        swing = np.stack([rotate(q, lv) for lv in lev], axis=1)
        out.append(bf.predictions(xs, qs, lat) + swing)
    return out


# ---------------------------------------------------------------------------------------------------- search
def _candidate(params: KalmanParams, manifold: bool) -> Candidate:
    if manifold:
        return Candidate(params.rot_horizontal, params.rot_vertical, params.rot_noise)
    return Candidate(params.pos_horizontal, params.pos_vertical, params.pos_noise)


def with_group(params: KalmanParams, group: str, value) -> KalmanParams:
    """``params`` with one group set: a lever tuple; (velocity_tau_s, accel_tau_s, accel level) for an axis group
    (``jerk_psd`` = 2 level^2 / accel_tau_s: the level is the stationary acceleration, comparable across
    accel_tau_s); (target_horizontal, target_vertical) for ``pos_targets`` / ``rot_targets``; (window_s,
    rate_per_s) for ``pos_noise`` / ``rot_noise``."""
    if group == LEVER:
        return replace(params, **{LEVER: value})
    if group in ("pos_noise", "rot_noise"):
        window, rate = value
        return replace(params, **{group: replace(getattr(params, group), window_s=window, rate_per_s=rate)})
    if group in TARGET_GRIDS:
        name = group.replace("targets", "noise")
        th, tv = value
        return replace(params, **{name: replace(getattr(params, name), target_horizontal=th, target_vertical=tv)})
    vt, at, level = value
    psd = 2.0 * level * level / at
    return replace(params, **{group: replace(getattr(params, group), velocity_tau_s=vt, accel_tau_s=at, jerk_psd=psd)})


#: how each dimension of a group's grid moves when its best value is on an edge (multiplicatively for positive
#: quantities, by its step for target correlations) and how far: velocity_tau_s, accel_tau_s (below about a tenth
#: of a sample interval it no longer changes the predictions: the optimum lies on the ridge accel_tau_s -> 0 at a
#: fixed jerk_psd accel_tau_s^2), acceleration level; targets within +-0.9; the adaptation's window (at least
#: about 15 samples, so that its moments are statistics) and rate
_BOUNDS = {
    "motion": [(0.05, 5.0), (0.00125, 1.0), (0.5, 200.0)],
    "targets": [(-0.9, 0.9), (-0.9, 0.9)],
    "noise": [(0.25, 8.0), (0.3, 30.0)],
}


def _kind(group: str) -> str:
    return "motion" if group in MOTION_GRIDS else "targets" if group in TARGET_GRIDS else "noise"


def dims_for(group: str, quick: bool) -> list[list[float]] | None:
    """The grid's dimensions of ``group`` (None for the lever, whose grid is a fixed list)."""
    if group == LEVER:
        return None
    grids = {**MOTION_GRIDS, **TARGET_GRIDS, "pos_noise": NOISE_GRID, "rot_noise": NOISE_GRID}[group]
    if quick:
        return [list(v[1:2]) if i < len(grids) - 1 or len(grids) == 2 else list(v[1:3]) for i, v in enumerate(grids)]
    return [list(v) for v in grids]


def grid_of(group: str, dims: list[list[float]] | None, quick: bool) -> list[tuple]:
    if dims is None:
        return LEVER_GRID[::5] if quick else LEVER_GRID
    return list(itertools.product(*dims))


def shift_edges(group: str, dims: list[list[float]], best: tuple) -> bool:
    """Move every dimension whose best value is on an edge of its grid one step outwards (the grid keeps its
    size), within _BOUNDS. Returns whether any moved."""
    moved = False
    kind = _kind(group)
    for d, values in enumerate(dims):
        if len(values) < 2:
            continue
        i = values.index(best[d])
        if i not in (0, len(values) - 1):
            continue
        if kind == "targets":
            step = values[1] - values[0]
            new = round(values[0] - step if i == 0 else values[-1] + step, 6)
        else:
            new = values[0] ** 2 / values[1] if i == 0 else values[-1] ** 2 / values[-2]
            new = float(f"{new:.4g}")
        lo, hi = _BOUNDS[kind][d]
        if not lo - 1e-12 <= new <= hi + 1e-12:
            continue
        dims[d] = [new, *values[:-1]] if i == 0 else [*values[1:], new]
        moved = True
    return moved


def candidate_maes(cases: list[Case], base: KalmanParams, group: str, grid: list[tuple]) -> np.ndarray:
    """(case, LAT, candidate) MAE (position m or angle deg) of every candidate of ``group``'s grid on every case,
    the other groups at ``base``."""
    manifold = group.startswith("rot")
    params = [with_group(base, group, g) for g in grid]
    cands = [_candidate(p, manifold) for p in params]
    levers = [p.pivot_to_device_m for p in params]
    out = np.zeros((len(cases), len(LATS_S), len(grid)))
    chunk = 96
    for c, case in enumerate(cases):
        q_pred = None
        if not manifold:
            q_pred = [q for _, q in KalmanPredictor(base).predict_trace_lats(case.trace, LATS_S)]
        for lo in range(0, len(grid), chunk):
            sl = slice(lo, lo + chunk)
            preds = batch_predictions(cands[sl], levers[sl], case.trace, base, q_pred, manifold)
            for j, (k, p, q) in enumerate(case.targets):
                pred = preds[j][k]
                if manifold:
                    dot = np.abs(np.sum(pred * q[:, None, :], axis=-1))
                    out[c, j, sl] = np.degrees(2 * np.arccos(np.minimum(1.0, dot))).mean(0)
                else:
                    out[c, j, sl] = np.linalg.norm(pred - p[:, None, :], axis=-1).mean(0)
    return out


def angle_maes(cases: list[Case], candidates: list[KalmanParams]) -> np.ndarray:
    """(case, LAT, candidate) angle MAE (deg) of the orientation filters of ``candidates`` (the batch filter: their
    orientation groups, adaptation and limits; the limits are the first candidate's) on every case."""
    cands = [_candidate(p, True) for p in candidates]
    out = np.zeros((len(cases), len(LATS_S), len(cands)))
    for c, case in enumerate(cases):
        preds = batch_predictions(cands, None, case.trace, candidates[0], None, True)
        for j, (k, _, q) in enumerate(case.targets):
            dot = np.abs(np.sum(preds[j][k] * q[:, None, :], axis=-1))
            out[c, j] = np.degrees(2 * np.arccos(np.minimum(1.0, dot))).mean(0)
    return out


def relative_score(maes: np.ndarray, cases: list[Case], idx: np.ndarray, col: int) -> np.ndarray:
    """Per candidate: mean over LATs of (mean MAE over the cases ``idx``) / (cv's), averaged over the headsets among
    them with equal weight. ``maes``: (case, LAT, B)."""
    headsets = sorted({cases[i].headset for i in idx})
    total = 0.0
    for hs in headsets:
        sub = np.array([i for i in idx if cases[i].headset == hs])
        cv = np.array([cases[i].cv[:, col] for i in sub])  # (n, LAT)
        total = total + (maes[sub].mean(0) / cv.mean(0)[:, None]).mean(0)
    return total / len(headsets)


def fit(
    cases: list[Case],
    folds: list[np.ndarray],
    quick: bool,
    rounds: int,
    groups: tuple[str, ...] = GROUPS,
    start: KalmanParams | None = None,
    log=print,
) -> list[KalmanParams]:
    """One KalmanParams per fold (the cases each is fitted on), from ``start`` (default START). While a group is
    searched the others are held at the last fold's fit (for one fold, its own). Coordinate descent over
    ``groups``; a grid whose best value (for the last fold) lies on an edge is moved outwards (within _BOUNDS) and
    searched again, up to twice per group and round."""
    fitted = [start or START for _ in folds]
    all_dims = {group: dims_for(group, quick) for group in groups}
    for rnd in range(rounds):
        for group in groups:
            t0 = time.time()
            col = 1 if group.startswith("rot") else 0
            dims = all_dims[group]
            for attempt in range(3):
                grid = grid_of(group, dims, quick)
                maes = candidate_maes(cases, fitted[-1], group, grid)
                best = [grid[int(np.argmin(relative_score(maes, cases, idx, col)))] for idx in folds]
                if dims is None or attempt == 2 or not shift_edges(group, dims, best[-1]):
                    break
            for f in range(len(folds)):
                fitted[f] = with_group(fitted[f], group, best[f])
            log(
                f"  round {rnd + 1}: {group} ({len(grid)} candidates, {attempt + 1} grid(s), {time.time() - t0:.0f} s)"
                f" -> {describe(fitted[-1], group)}",
                flush=True,
            )
    return fitted


def describe(params: KalmanParams, group: str) -> str:
    value = getattr(params, group.replace("targets", "noise"))
    if group == LEVER:
        return f"({value[0]:g}, {value[1]:g}, {value[2]:g}) m"
    if isinstance(value, NoiseAdaptation):
        return (
            f"target_horizontal={value.target_horizontal:g} target_vertical={value.target_vertical:g} "
            f"window_s={value.window_s:g} rate_per_s={value.rate_per_s:g}"
        )
    level = math.sqrt(value.jerk_psd * value.accel_tau_s / 2.0)
    return (
        f"velocity_tau_s={value.velocity_tau_s:g} accel_tau_s={value.accel_tau_s:g} jerk_psd={value.jerk_psd:.4g} "
        f"(accel level {level:.3g}/s^2)"
    )


def self_check(trace: Trace) -> float:
    """The batch filter (lever and noise adaptation included) against the production filter on a 30 s piece of a
    real trace, at every LAT: the largest difference (m or rad-ish quaternion components)."""
    piece = trace.slice(0, 2200)
    params = START
    ref = KalmanPredictor(params).predict_trace_lats(piece, LATS_S)
    worst = 0.0
    for manifold in (False, True):
        q_pred = None if manifold else [q for _, q in ref]
        got = batch_predictions([_candidate(params, manifold)], None, piece, params, q_pred, manifold)
        worst = max(worst, *(np.max(np.abs(g[:, 0] - r[1 if manifold else 0])) for g, r in zip(got, ref, strict=True)))
    if worst > 1e-9:
        raise SystemExit(f"self-check failed: the batch filter differs from KalmanPredictor by {worst:g}")
    return worst


# ---------------------------------------------------------------------------------------------------- table
def summary(maes: np.ndarray, cases: list[Case], idx) -> np.ndarray:
    """(LAT, 2, 2): per LAT, (position mm, angle deg) x (MAE, ratio to cv) over the cases ``idx``."""
    idx = list(idx)
    m = maes[idx].mean(0)
    cv = np.array([cases[i].cv for i in idx]).mean(0)
    return np.stack([m * np.array([1e3, 1.0]), m / cv], -1)


def row(label: str, s: np.ndarray, cv: np.ndarray | None = None) -> str:
    cells = " ".join(
        f"{s[j, 1, 0]:.3f} ({s[j, 1, 1]:.3f}) / {s[j, 0, 0]:.2f} ({s[j, 0, 1]:.3f})" for j in range(len(LATS_S))
    )
    return f"{label:<34} {cells}"


def load_sets(hololens: Path, eyenavgs: Path) -> list[Case]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the short last lines and lone last eye rows of the recordings
        holo = load_traces([hololens / f"{i}.csv" for i in range(1, 11)])
        quest = load_traces([eyenavgs])
    return [Case.of(t, "hololens") for t in holo.values()] + [Case.of(t, "quest") for t in quest.values()]


def params_to_json(params: KalmanParams) -> dict:
    return asdict(params)


def params_from_json(d: dict) -> KalmanParams:
    kw = dict(d)
    for g in ("pos_horizontal", "pos_vertical", "rot_horizontal", "rot_vertical"):
        kw[g] = AxisModel(**kw[g])
    for g in ("pos_noise", "rot_noise"):
        kw[g] = NoiseAdaptation(**kw[g]) if kw[g] is not None else None
    kw[LEVER] = tuple(kw[LEVER])
    return KalmanParams(**kw)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hololens", type=Path, default=SHARED / "hololens")
    ap.add_argument("--eyenavgs", type=Path, default=SHARED / "eyenavgs")
    ap.add_argument("--quick", action="store_true", help="small grids and one round (a smoke run)")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument(
        "--only",
        choices=["hololens", "quest", "louo", "both"],
        nargs="+",
        default=None,
        help="which fits to run (default: hololens quest louo; both: on the two headsets together, not in the table)",
    )
    ap.add_argument("--save", type=Path, default=None, metavar="DIR", help="write each fit to DIR/NAME.json")
    ap.add_argument(
        "--load", type=Path, nargs="+", default=None, metavar="DIR", help="read the fits from DIR(s) instead of fitting"
    )
    args = ap.parse_args(argv)
    rounds = 1 if args.quick else args.rounds
    t_start = time.time()
    cases = load_sets(args.hololens, args.eyenavgs)
    holo = np.array([i for i, c in enumerate(cases) if c.headset == "hololens"])
    quest = np.array([i for i, c in enumerate(cases) if c.headset == "quest"])
    print(f"{len(holo)} HoloLens traces, {len(quest)} Quest Pro recordings; loaded in {time.time() - t_start:.0f} s")
    worst = max(self_check(cases[holo[0]].trace), self_check(cases[quest[0]].trace))
    print(f"self-check: the batch filter gives KalmanPredictor's predictions to {worst:.1e}")
    only = set(args.only or ["hololens", "quest", "louo"])
    fits: dict[str, KalmanParams] = {}
    louo: dict[str, KalmanParams] = {}
    for directory in args.load or []:
        for path in sorted(directory.glob("*.json")):
            saved = json.loads(path.read_text())
            if path.stem == "louo":
                louo.update({u: params_from_json(v) for u, v in saved.items()})
            else:
                fits[path.stem] = params_from_json(saved)
        only = set(fits) | ({"louo"} if louo else set())
    for name, train in (("hololens", holo), ("quest", quest), ("both", np.arange(len(cases)))):
        if args.load or (name not in only and not (name == "quest" and "louo" in only)):
            continue
        print(f"fitting on {name} ({len(train)} recordings)", flush=True)
        sub = [cases[i] for i in train]
        folds = [np.arange(len(sub))]
        users = []
        if name == "quest" and "louo" in only:
            users = sorted({c.user for c in sub})
            folds = [np.array([j for j, c in enumerate(sub) if c.user != u]) for u in users] + folds
        # on the HoloLens the motion model and the lever are issue 7's fit (benchmarks/tune_kalman.py, on these
        # traces): only the adaptation is fitted; elsewhere everything is
        groups = ADAPTATION_GROUPS if name == "hololens" else GROUPS
        fitted = fit(sub, folds, args.quick, rounds, groups)
        if name != "quest" or "quest" in only:
            fits[name] = fitted[-1]
        louo.update(zip(users, fitted[:-1], strict=False))
        if args.save:
            args.save.mkdir(parents=True, exist_ok=True)
            if name in fits:
                (args.save / f"{name}.json").write_text(json.dumps(params_to_json(fits[name]), indent=1))
            if users:
                saved = {u: params_to_json(p) for u, p in zip(users, fitted[:-1], strict=True)}
                (args.save / "louo.json").write_text(json.dumps(saved, indent=1))
    # score with the production predictor
    print(f"\nfitted in {time.time() - t_start:.0f} s; online protocol, geodesic angle")
    print("MAE angle deg (ratio to cv) / position mm (ratio to cv), mean over the recordings scored")
    head = " ".join(f"{int(lat * 1e3):>4} ms".center(31) for lat in LATS_S)
    print(f"{'fit -> scored on':<34} {head}")
    cvm = production_maes(cases, None)
    print(row("cv, HoloLens", summary(cvm, cases, holo)))
    print(row("cv, Quest", summary(cvm, cases, quest)))
    old = production_maes(cases, KalmanParams(pos_noise=None, rot_noise=None))
    print(row("issue 7 kalman, HoloLens", summary(old, cases, holo)))
    print(row("issue 7 kalman, Quest", summary(old, cases, quest)))
    if "hololens" in fits:
        print(row("HoloLens -> Quest", summary(production_maes(cases, fits["hololens"]), cases, quest)))
    if "quest" in fits:
        print(row("Quest -> HoloLens", summary(production_maes(cases, fits["quest"]), cases, holo)))
    if louo:
        m = np.zeros((len(cases), len(LATS_S), 2))
        for u, params in louo.items():
            idx = [i for i in quest if cases[i].user == u]
            m[idx] = production_maes([cases[i] for i in idx], params)
        print(row("Quest, leave one user out", summary(m, cases, quest)))
    if "both" in fits:
        both = production_maes(cases, fits["both"])
        print(row("both -> HoloLens (in-sample)", summary(both, cases, holo)))
        print(row("both -> Quest (in-sample)", summary(both, cases, quest)))
    default = production_maes(cases, KalmanParams())
    print(row("the default KalmanParams(), HoloLens", summary(default, cases, holo)))
    print(row("the default KalmanParams(), Quest", summary(default, cases, quest)))
    for name, params in fits.items():
        print(f"\nfitted on {name}:")
        for group in GROUPS:
            print(f"  {group}: {describe(params, group)}")
    print(f"\ntotal {time.time() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
