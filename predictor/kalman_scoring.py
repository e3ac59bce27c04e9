"""Scoring ``kalman`` parameter sets on recordings, many at once: what the fits (benchmarks/fit_adaptive_kalman.py)
and the cross-headset test share.

A :class:`Case` is one recording in the online protocol with, per look-ahead time of :data:`LATS_S`, the samples
whose predictions are scored and their true poses (as ``vvcast eval`` scores them) and ``cv``'s MAE on it; the
fits rank candidates by their MAE relative to ``cv``'s. Candidates run through :mod:`predictor.kalman_batch` (the
production filter's numbers); :func:`production_maes` scores with :class:`KalmanPredictor` itself.

A *group* is what one step of a fit varies: the lever ``pivot_to_device_m``; an axis group's motion model
(``pos_horizontal``, ``pos_vertical``, ``rot_horizontal``, ``rot_vertical``); a filter's two adaptation targets
(``pos_targets``, ``rot_targets``); or its adaptation window and rate (``pos_noise``, ``rot_noise``).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace

import numpy as np

from predictor.cv import ConstantVelocityPredictor
from predictor.evaluation.evaluate import scored_truth
from predictor.kalman import AxisModel, KalmanParams, KalmanPredictor
from predictor.kalman_batch import FilterCandidate, batch_predictions
from predictor.noise_adaptation import NoiseAdaptation
from predictor.traces.types import Trace

#: the look-ahead times scored (s): 20-100 ms, the evaluation's
LATS_S = (0.02, 0.04, 0.06, 0.08, 0.10)
LEVER = "pivot_to_device_m"
TARGET_GROUPS = ("pos_targets", "rot_targets")
#: where the adaptation's fits start: the fixed-noise filter's motion model and lever (the ``KalmanParams``
#: defaults) with the adaptation switched on at neutral targets
ADAPTIVE_START = KalmanParams(
    pos_noise=NoiseAdaptation(0.1, 0.1, window_s=1.0, rate_per_s=3.0),
    rot_noise=NoiseAdaptation(0.0, -0.1, window_s=1.0, rate_per_s=3.0),
)


@dataclass
class Case:
    """One recording: its samples, per LAT which predictions are scored and against what (true positions m,
    unit quaternions x, y, z, w), and ``cv``'s MAE ``(LAT, 2)``: position (m), geodesic angle (deg)."""

    trace: Trace
    headset: str
    user: str
    targets: list
    cv: np.ndarray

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


def _angle_deg(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Geodesic angle (deg) between unit quaternions, broadcasting."""
    return np.degrees(2 * np.arccos(np.minimum(1.0, np.abs(np.sum(pred * true, axis=-1)))))


def mae_of(case: Case, preds: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """(LAT, 2) MAE of position (m) and geodesic angle (deg) of per-LAT predictions (N, 3) / (N, 4)."""
    out = np.zeros((len(LATS_S), 2))
    for j, (k, p, q) in enumerate(case.targets):
        pp, pq = preds[j]
        out[j, 0] = np.linalg.norm(pp[k] - p, axis=1).mean()
        out[j, 1] = _angle_deg(pq[k], q).mean()
    return out


def production_maes(cases: Sequence[Case], params: KalmanParams | None) -> np.ndarray:
    """(case, LAT, 2) MAE of the production KalmanPredictor (``None``: cv)."""
    out = []
    for c in cases:
        pred = KalmanPredictor(params) if params is not None else ConstantVelocityPredictor()
        out.append(mae_of(c, pred.predict_trace_lats(c.trace, LATS_S)))
    return np.array(out)


def with_group(params: KalmanParams, group: str, value) -> KalmanParams:
    """``params`` with one group set: a lever tuple (m); (velocity_tau_s, accel_tau_s, accel level) for an axis
    group (``jerk_psd`` = 2 level^2 / accel_tau_s: the level is the stationary acceleration, units/s^2,
    comparable across accel_tau_s); (target_horizontal, target_vertical) for ``pos_targets`` / ``rot_targets``;
    (window_s, rate_per_s) for ``pos_noise`` / ``rot_noise``."""
    if group == LEVER:
        return replace(params, **{LEVER: value})
    if group in ("pos_noise", "rot_noise"):
        window, rate = value
        return replace(params, **{group: replace(getattr(params, group), window_s=window, rate_per_s=rate)})
    if group in TARGET_GROUPS:
        name = group.replace("targets", "noise")
        th, tv = value
        return replace(params, **{name: replace(getattr(params, name), target_horizontal=th, target_vertical=tv)})
    vt, at, level = value
    psd = 2.0 * level * level / at
    return replace(params, **{group: replace(getattr(params, group), velocity_tau_s=vt, accel_tau_s=at, jerk_psd=psd)})


def candidate_maes(cases: Sequence[Case], base: KalmanParams, group: str, grid: Sequence[tuple]) -> np.ndarray:
    """(case, LAT, candidate) MAE (position m or angle deg) of every candidate of ``group``'s grid on every case,
    the other groups at ``base``."""
    orientation = group.startswith("rot")
    params = [with_group(base, group, g) for g in grid]
    cands = [FilterCandidate.of(p, orientation) for p in params]
    levers = [p.pivot_to_device_m for p in params]
    out = np.zeros((len(cases), len(LATS_S), len(grid)))
    chunk = 96  # candidates per batch: bounds the states' memory (N x B x 9 floats)
    for c, case in enumerate(cases):
        q_pred = None
        if not orientation:
            q_pred = [q for _, q in KalmanPredictor(base).predict_trace_lats(case.trace, LATS_S)]
        for lo in range(0, len(grid), chunk):
            sl = slice(lo, lo + chunk)
            preds = batch_predictions(cands[sl], case.trace, base, orientation, LATS_S, levers[sl], q_pred)
            for j, (k, p, q) in enumerate(case.targets):
                pred = preds[j][k]
                if orientation:
                    out[c, j, sl] = _angle_deg(pred, q[:, None, :]).mean(0)
                else:
                    out[c, j, sl] = np.linalg.norm(pred - p[:, None, :], axis=-1).mean(0)
    return out


def angle_maes(cases: Sequence[Case], candidates: Sequence[KalmanParams]) -> np.ndarray:
    """(case, LAT, candidate) angle MAE (deg) of the orientation filters of ``candidates`` (their orientation
    groups and adaptation; the limits are the first candidate's) on every case."""
    cands = [FilterCandidate.of(p, True) for p in candidates]
    out = np.zeros((len(cases), len(LATS_S), len(cands)))
    for c, case in enumerate(cases):
        preds = batch_predictions(cands, case.trace, candidates[0], True, LATS_S)
        for j, (k, _, q) in enumerate(case.targets):
            out[c, j] = _angle_deg(preds[j][k], q[:, None, :]).mean(0)
    return out


def relative_score(maes: np.ndarray, cases: Sequence[Case], idx: np.ndarray, col: int) -> np.ndarray:
    """Per candidate: mean over LATs of (mean MAE over the cases ``idx``) / (cv's), averaged over the headsets among
    them with equal weight. ``maes``: (case, LAT, B); ``col``: 0 position, 1 angle."""
    headsets = sorted({cases[i].headset for i in idx})
    total = 0.0
    for hs in headsets:
        sub = np.array([i for i in idx if cases[i].headset == hs])
        cv = np.array([cases[i].cv[:, col] for i in sub])  # (n, LAT)
        total = total + (maes[sub].mean(0) / cv.mean(0)[:, None]).mean(0)
    return total / len(headsets)


def params_to_json(params: KalmanParams) -> dict:
    """``params`` as plain JSON values (the fits' saved files)."""
    return asdict(params)


def params_from_json(d: dict) -> KalmanParams:
    """The :class:`KalmanParams` of :func:`params_to_json`'s output."""
    kw = dict(d)
    for g in ("pos_horizontal", "pos_vertical", "rot_horizontal", "rot_vertical"):
        kw[g] = AxisModel(**kw[g])
    for g in ("pos_noise", "rot_noise"):
        kw[g] = NoiseAdaptation(**kw[g]) if kw[g] is not None else None
    kw[LEVER] = tuple(kw[LEVER])
    return KalmanParams(**kw)
