"""Fit the ``kalman`` predictor's motion parameters on the HoloLens traces, with leave-one-trace-out cross-validation.

    .venv/bin/python -m benchmarks.tune_kalman [TRACE_DIR] [--quick] [--save-folds PATH]   (from the repository root)

What is fitted: the lever from the head's pivot to the headset, ``pivot_to_device_m`` (its forward and up
components; the position filter tracks the pivot), and per group of axes (position x/z, position y, orientation
about x/z, orientation about y; see predictor/kalman.py): the rate damping time constant ``velocity_tau_s``, the
acceleration time constant ``accel_tau_s`` and the jerk noise density ``jerk_psd`` (relative to a fixed
measurement noise, not adapted: only their ratio matters to the gains; the noise adaptation is fitted on top of
this fit by benchmarks/fit_adaptive_kalman.py). The reset, jump and horizon thresholds are physical limits, not
fitted.

How: every candidate of a fixed grid is run on every trace, in both protocols (online on the raw samples,
resampled to 5 ms as the paper does), at LAT 20-100 ms; a candidate's score on a set of traces is the mean over
protocols and LATs of its MAE divided by ``cv``'s MAE on the same traces. Grid search makes leave-one-trace-out
exact and cheap: for each held-out trace the grid point that scores best on the other nine is chosen and scored on
the held-out one. Groups are fitted one after another (coordinate descent, two rounds), each fold on its own.
The table printed at the end is what docs/predictors.md reports; ``--save-folds`` writes every fold's parameters
(tests/predictor/test_kalman_targets.py scores each held-out trace with its fold's). The candidates run through
predictor/kalman_batch.py, the production filter vectorised over candidates.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from benchmarks import crossval
from benchmarks.crossval import LATS_S, PROTOCOLS
from predictor import quaternion as quat
from predictor.cv import ConstantVelocityPredictor
from predictor.kalman import VERTICAL_AXIS, AxisModel, KalmanParams, KalmanPredictor
from predictor.kalman_batch import FilterCandidate, batch_predictions
from predictor.traces.types import Trace

LEVER = "pivot_to_device_m"
#: what the fit starts from and holds fixed: the measurement noise, not adapted (the adaptation is fitted on top of
#: this fit by benchmarks/fit_adaptive_kalman.py; only the noise's ratio to jerk_psd matters to the gains)
START = KalmanParams(pos_noise=None, rot_noise=None)
GROUPS = (LEVER, "pos_horizontal", "pos_vertical", "rot_horizontal", "rot_vertical")
#: candidate levers (m, head frame: x right, y up, z forward): forward x up components
LEVER_GRID = [(0.0, up, fw) for fw in (0.0, 0.04, 0.06, 0.08, 0.1, 0.12) for up in (-0.03, -0.015, 0.0, 0.015)]


# ---------------------------------------------------------------------------------------------------- data
class Case(crossval.Case):
    """One trace in one protocol (benchmarks.crossval.Case: the samples and, per LAT, which predictions are scored
    and against what), the true orientations normalised, with a cache of the production filter's orientations."""

    def __init__(self, trace: Trace, protocol: str) -> None:
        super().__init__(trace, protocol, LATS_S)
        self.targets = [(k, p, quat.normalise(q)) for k, p, q in self.targets]
        self._orientations: dict[tuple, list[np.ndarray]] = {}

    def predicted_orientations(self, params: KalmanParams) -> list[np.ndarray]:
        """Per LAT, the production KalmanPredictor's predicted quaternions (N, 4) on this case's samples. They
        depend only on the orientation groups and the limits, not on the position groups or the lever, so they are
        computed once per distinct orientation model (the position groups' searches swing the lever with them)."""
        key = (params.rot_horizontal, params.rot_vertical, params.gap_reset_s, params.jump_rad, params.max_horizon_s)
        if key not in self._orientations:
            preds = KalmanPredictor(params).predict_trace_lats(self.trace, LATS_S)
            self._orientations = {key: [q for _, q in preds]}  # the previous model is not needed again
        return self._orientations[key]


def mae_of(case: Case, preds: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """(LAT, 2) MAE of position (m) and geodesic angle (deg) of per-LAT predictions (N, 3) / (N, 4)."""
    out = np.zeros((len(LATS_S), 2))
    for j, (k, p, q) in enumerate(case.targets):
        pp, pq = preds[j]
        out[j, 0] = np.linalg.norm(pp[k] - p, axis=1).mean()
        out[j, 1] = quat.geodesic_angle_deg(pq[k], q, assume_unit=True).mean()
    return out


def candidate_maes(cases: list[Case], pairs, params: KalmanParams, manifold: bool) -> np.ndarray:
    """(len(cases), LAT, B) MAE (position m or angle deg) of every candidate (horizontal, vertical) AxisModel pair
    on every case: predictor/kalman_batch.py's filter with ``params``' limits, lever and noise adaptation."""
    noise = params.rot_noise if manifold else params.pos_noise
    cands = [FilterCandidate(h, v, noise) for h, v in pairs]
    out = np.zeros((len(cases), len(LATS_S), len(pairs)))
    for c, case in enumerate(cases):
        q_pred = None if manifold else case.predicted_orientations(params)
        preds = batch_predictions(cands, case.trace, params, manifold, LATS_S, None, q_pred)
        for j, (k, p, q) in enumerate(case.targets):
            pred = preds[j][k]
            if manifold:
                out[c, j] = quat.geodesic_angle_deg(pred, q[:, None, :], assume_unit=True).mean(0)
            else:
                out[c, j] = np.linalg.norm(pred - p[:, None, :], axis=-1).mean(0)
    return out


# ---------------------------------------------------------------------------------------------------- search
#: per group: velocity_tau_s, accel_tau_s and the stationary acceleration level (units/s^2) candidates, around the
#: region a coarser exploration found (docs/predictors.md)
GRIDS = {
    "pos_horizontal": ([0.5, 0.7, 1.0, 1.5, 2.0], [0.1, 0.2, 0.3, 0.5], [1.0, 1.5, 2.0, 3.0]),
    "pos_vertical": ([0.15, 0.2, 0.3], [0.0025, 0.005], [32.0, 45.0, 63.0, 89.0]),
    "rot_horizontal": ([0.1, 0.12, 0.15], [0.0025, 0.005, 0.01], [12.0, 18.0, 27.0, 40.0]),
    "rot_vertical": ([0.5, 0.7, 1.0], [0.00125, 0.0025], [20.0, 28.0, 40.0, 57.0]),
}


def lever_maes(cases: list[Case], params: KalmanParams, levers: list[tuple[float, float, float]]) -> np.ndarray:
    """(len(cases), LAT, len(levers)) position MAE (m) of the production KalmanPredictor with each lever."""
    out = np.zeros((len(cases), len(LATS_S), len(levers)))
    for b, lever in enumerate(levers):
        kp = KalmanPredictor(replace(params, pivot_to_device_m=lever))
        for c, case in enumerate(cases):
            out[c, :, b] = mae_of(case, kp.predict_trace_lats(case.trace, LATS_S))[:, 0]
    return out


def grid_for(group: str, quick: bool) -> list[tuple[float, float, float]]:
    """(velocity_tau_s, accel_tau_s, jerk_psd) candidates of one group. jerk_psd is set through the stationary
    acceleration level it implies, sqrt(jerk_psd * accel_tau_s / 2) (units/s^2), comparable across accel_tau_s.
    ``quick``: the middle of each axis of the grid and its neighbours in level only (a smoke run)."""
    vtaus, ataus, levels = GRIDS[group]
    if quick:
        vtaus, ataus = vtaus[1:2], ataus[1:2]
    return [(vt, at, 2.0 * lv * lv / at) for vt, at, lv in itertools.product(vtaus, ataus, levels)]


def with_group(params: KalmanParams, group: str, vt: float, at: float, psd: float) -> KalmanParams:
    old: AxisModel = getattr(params, group)
    return replace(params, **{group: replace(old, velocity_tau_s=vt, accel_tau_s=at, jerk_psd=psd)})


def relative_score(maes: np.ndarray, cv: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Mean over LATs of (mean MAE over the traces idx) / (cv's), per candidate: maes (trace, LAT, B)."""
    return (maes[idx].mean(0) / cv[idx].mean(0)[:, None]).mean(0)


def fit(traces: list[Trace], quick: bool, rounds: int) -> tuple[list[KalmanParams], KalmanParams]:
    """Leave-one-trace-out: one KalmanParams per held-out trace (fitted on the others), and one fitted on all.

    Coordinate descent over the four groups. While one group's grid is searched the other groups are held at
    their all-trace fit of the previous step; every candidate's MAE is computed on every trace once, and each fold
    picks its own best candidate from the other traces' MAEs. (The position and orientation filters are
    independent; the two groups of one filter interact only through the error norm.)"""
    cases = {proto: [Case(tr, proto) for tr in traces] for proto in PROTOCOLS}
    cv = {
        proto: np.stack(
            [mae_of(c, ConstantVelocityPredictor().predict_trace_lats(c.trace, LATS_S)) for c in cases[proto]]
        )
        for proto in PROTOCOLS
    }
    n = len(traces)
    folds = [train for _, train in crossval.folds(n)] + [np.arange(n)]
    fitted = [START for _ in folds]
    for rnd in range(rounds):
        for group in GROUPS:
            t0 = time.time()
            manifold = group.startswith("rot")
            col = 1 if manifold else 0
            base = fitted[-1]
            if group == LEVER:
                grid = LEVER_GRID[::5] if quick else LEVER_GRID
                maes = {proto: lever_maes(cases[proto], base, grid) for proto in PROTOCOLS}
            else:
                grid = grid_for(group, quick)
                pairs = []
                for vt, at, psd in grid:
                    cand = with_group(base, group, vt, at, psd)
                    pairs.append(
                        (cand.rot_horizontal, cand.rot_vertical)
                        if manifold
                        else (cand.pos_horizontal, cand.pos_vertical)
                    )
                maes = {proto: candidate_maes(cases[proto], pairs, base, manifold) for proto in PROTOCOLS}
            for f, idx in enumerate(folds):
                score = sum(relative_score(maes[proto], cv[proto][:, :, col], idx) for proto in PROTOCOLS)
                best = grid[int(np.argmin(score))]
                if group == LEVER:
                    fitted[f] = replace(fitted[f], **{LEVER: best})
                else:
                    fitted[f] = with_group(fitted[f], group, *best)
            print(
                f"round {rnd + 1}: {group} ({len(grid)} candidates, {time.time() - t0:.0f} s): all traces -> "
                f"{describe(getattr(fitted[-1], group))}",
                flush=True,
            )
    return fitted[:-1], fitted[-1]


def describe(m: AxisModel | tuple[float, float, float]) -> str:
    if isinstance(m, tuple):
        return f"({m[0]:g}, {m[1]:g}, {m[2]:g}) m"
    level = math.sqrt(m.jerk_psd * m.accel_tau_s / 2.0)
    return (
        f"velocity_tau_s={m.velocity_tau_s:g} accel_tau_s={m.accel_tau_s:g} jerk_psd={m.jerk_psd:.4g} "
        f"(accel level {level:.3g}/s^2)"
    )


def evaluate_params(trace: Trace, params: KalmanParams) -> dict[str, np.ndarray]:
    """(LAT, 2) MAE of the production KalmanPredictor with ``params`` on one trace, per protocol."""
    out = {}
    for proto in PROTOCOLS:
        case = Case(trace, proto)
        out[proto] = mae_of(case, KalmanPredictor(params).predict_trace_lats(case.trace, LATS_S))
    return out


def self_check(trace: Trace) -> None:
    """The batch filter, pivot lever included, must give the production filter's numbers (on a 20 s piece of a
    real trace, at every LAT; tests/predictor/test_kalman_batch.py checks it step for step)."""
    piece = trace.slice(0, 1200)
    params = START
    ref = KalmanPredictor(params).predict_trace_lats(piece, LATS_S)
    for manifold in (False, True):
        pairs = [
            (params.rot_horizontal, params.rot_vertical) if manifold else (params.pos_horizontal, params.pos_vertical)
        ]
        q_pred = None if manifold else [q for _, q in ref]
        noise = params.rot_noise if manifold else params.pos_noise
        got = batch_predictions([FilterCandidate(*pairs[0], noise)], piece, params, manifold, LATS_S, None, q_pred)
        err = max(np.max(np.abs(g[:, 0] - r[1 if manifold else 0])) for g, r in zip(got, ref, strict=True))
        if err > 1e-9:
            raise SystemExit(f"self-check failed: the batch filter differs from KalmanPredictor by {err:g}")


def linear_bound(traces: list[Trace], protocol: str, lat_s: float, history_s: float = 0.2) -> tuple[float, float]:
    """How far any linear predictor of the orientation from its own recent history can get (a reference point for
    the targets): least squares of the rotation over ``lat_s`` (rotation vector, world frame) on the rotation
    vectors from each of the samples of the last ``history_s`` to the current one, one coefficient vector for the
    vertical axis and one for the horizontal ones, fitted leave-one-trace-out. Nominal sample spacing is assumed
    (the online protocol's jitter is ignored) and windows that contain a gap over 50 ms are left out.

    Returns (its mean geodesic error in degrees, cv's on the same predictions)."""
    feats, targets, cvs, owner = [], [], [], []
    for i, tr in enumerate(traces):
        case = Case(tr, protocol)
        t, q = case.trace.t_s, case.trace.orientation_xyzw
        lags = int(round(history_s / (crossval.PAPER_STEP_MS / 1e3 if protocol == "resampled" else 1 / 60)))
        k, _, q_true = case.targets[LATS_S.index(lat_s)]
        ok = (k >= lags) & np.array([np.diff(t[max(j - lags, 0) : j + 1]).max(initial=0) < 0.05 for j in k])
        k, q_true = k[ok], q_true[ok]
        conj = quat.conjugate(q[k])
        f = np.stack(
            [quat.log_shortest(quat.multiply(q[k - j], conj)) for j in range(1, lags + 1)], axis=1
        )  # (n, lags, 3)
        feats.append(f)
        targets.append(quat.log_shortest(quat.multiply(q_true, conj)))
        cv_pred = ConstantVelocityPredictor().predict_trace_lats(case.trace, [lat_s])[0][1][k]
        cvs.append(quat.log_shortest(quat.multiply(cv_pred, conj)))
        owner.append(np.full(len(k), i))
    f, y, c, who = np.concatenate(feats), np.concatenate(targets), np.concatenate(cvs), np.concatenate(owner)
    pred = np.zeros_like(y)
    for i in range(len(traces)):
        test = who == i
        for axes in ([VERTICAL_AXIS], [a for a in range(3) if a != VERTICAL_AXIS]):
            x_train = f[~test][:, :, axes].transpose(0, 2, 1).reshape(-1, f.shape[1])
            coef = np.linalg.lstsq(x_train, y[~test][:, axes].reshape(-1), rcond=None)[0]
            pred[np.ix_(test, axes)] = (f[test][:, :, axes].transpose(0, 2, 1) @ coef).reshape(-1, len(axes))

    def err(a: np.ndarray) -> float:
        return float(np.degrees(quat.rotation_angle_rad(quat.multiply(quat.exp_rotvec(a), quat.exp_rotvec(-y)))).mean())

    return err(pred), err(c)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    crossval.add_trace_dir_argument(ap)
    ap.add_argument("--quick", action="store_true", help="a coarse grid and one round (a smoke run)")
    ap.add_argument("--linear-bound", action="store_true", help="only the linear-predictor reference at 60 ms")
    ap.add_argument(
        "--save-folds",
        type=Path,
        default=None,
        metavar="PATH",
        help="write each fold's fit (by held-out trace) and the all-trace fit to PATH as JSON",
    )
    args = ap.parse_args(argv)
    try:
        traces = crossval.load_traces(args.trace_dir)
    except FileNotFoundError as exc:
        print(exc, file=sys.stderr)
        return 2
    if args.linear_bound:
        for proto in PROTOCOLS:
            lin, cvm = linear_bound(traces, proto, 0.06)
            print(
                f"{proto}: LAT 60 ms, best linear predictor of orientation from 200 ms of its own history "
                f"(leave-one-trace-out): {lin:.3f} deg; cv on the same predictions {cvm:.3f} deg ({lin / cvm:.3f}x)"
            )
        return 0
    self_check(traces[0])
    t0 = time.time()
    per_fold, final = fit(traces, args.quick, 1 if args.quick else 2)
    if args.save_folds:
        saved = {"folds": {tr.name: asdict(p) for tr, p in zip(traces, per_fold, strict=True)}, "all": asdict(final)}
        args.save_folds.write_text(json.dumps(saved, indent=1) + "\n")
    print(f"fitted in {time.time() - t0:.0f} s\n\nfitted on all traces:")
    for group in GROUPS:
        print(f"  {group}: {describe(getattr(final, group))}")
    print("\nleave-one-trace-out (each trace scored with the parameters fitted on the other traces):")
    head = " ".join(f"{int(lat * 1000):>3}ms mm/deg (cv)".rjust(26) for lat in LATS_S)
    print(f"{'trace':>6} {'protocol':>9} {head}")
    sums = {proto: np.zeros((len(LATS_S), 2)) for proto in PROTOCOLS}
    cv_sums = {proto: np.zeros((len(LATS_S), 2)) for proto in PROTOCOLS}
    changed = 0
    for tr, params in zip(traces, per_fold, strict=True):
        changed += params != final
        res = evaluate_params(tr, params)
        for proto in PROTOCOLS:
            case = Case(tr, proto)
            cvm = mae_of(case, ConstantVelocityPredictor().predict_trace_lats(case.trace, LATS_S))
            sums[proto] += res[proto]
            cv_sums[proto] += cvm
            cells = " ".join(
                f"{res[proto][j, 0] * 1e3:6.2f}/{res[proto][j, 1]:.3f} ({cvm[j, 0] * 1e3:5.2f}/{cvm[j, 1]:.3f})"
                for j in range(len(LATS_S))
            )
            print(f"{tr.name:>6} {proto:>9} {cells}")
    for proto in PROTOCOLS:
        m, c = sums[proto] / len(traces), cv_sums[proto] / len(traces)
        cells = " ".join(
            f"{m[j, 0] * 1e3:6.2f}/{m[j, 1]:.3f} ({c[j, 0] * 1e3:5.2f}/{c[j, 1]:.3f})" for j in range(len(LATS_S))
        )
        print(f"{'mean':>6} {proto:>9} {cells}")
        ratio = " ".join(f"{m[j, 0] / c[j, 0]:.3f}/{m[j, 1] / c[j, 1]:.3f}".rjust(26) for j in range(len(LATS_S)))
        print(f"{'/cv':>6} {proto:>9} {ratio}")
    print(f"\n{changed} of {len(traces)} folds chose parameters different from the all-trace fit")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
