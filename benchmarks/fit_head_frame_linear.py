"""Experiment: the best linear correction of ``kalman``'s orientation found, scored by leave-one-trace-out.

    .venv/bin/python -m benchmarks.fit_head_frame_linear [TRACE_DIR] [--lat-ms 60] [--history times|samples]

What is fitted: one linear map from a feature vector to the rotation over the look-ahead ``h`` (the rotation vector
from the current sample's orientation to the true one, rad, in the current head frame), least absolute error (the
norm of the rotation-vector error, by iteratively reweighted least squares: closer to the MAE than squares), every
trace weighing the same. Features, all in the current head frame (x right, y up, z forward, Unity convention):
``kalman``'s own prediction (rotation vector from the sample to it), the orientation history (rotation vectors from
the sample to the orientation 1/60, 2/60, ... 12/60 s ago by SLERP between the two past samples around that time:
``--history times``, rate-independent; or to each of the past samples of the last 200 ms: ``--history samples``,
which ties the fit to the sample rate), the position history in the same way (m, times 10), and the up vector
(gravity direction). Windows that reach across a time step over 50 ms or a position step over 5 cm (a
relocalisation) are left out; ``cv``, ``kalman`` and the issue's bar (0.85x ``cv`` online, 0.80x ``kalman-paper``
resampled) are scored on the same predictions.

Fits: on each protocol alone, on both together, and across (fitted on one protocol, scored on the other: a stand-in
for a headset whose samples differ from the training data's). Leave-one-trace-out throughout: each trace is scored
with a model fitted on the other nine.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from benchmarks import crossval
from benchmarks.crossval import PAPER_STEP_MS, PROTOCOLS
from predictor.cv import ConstantVelocityPredictor
from predictor.kalman import KalmanPredictor
from predictor.kalman_paper import KalmanPaperPredictor
from predictor.quaternion import rotate
from predictor.traces.sampling import interpolate
from predictor.traces.types import Trace

BAR = {
    "online": ("cv", 0.85),
    "resampled": ("kalman-paper", 0.80),
}  # the withdrawn angle targets at 60 ms (docs/predictors.md)
HISTORY_STEP_S = 1 / 60  # also the online samples' nominal spacing (--history samples)
HISTORY_N = 12  # 200 ms
MAX_STEP_S = 0.05
MAX_JUMP_M = 0.05
POSITION_SCALE = 10.0


@dataclass
class Block:
    """One trace in one protocol: features (n, f), target rotation vectors (n, 3, rad, head frame), and the
    predictions of kalman, cv and the protocol's bar (cv online, kalman-paper resampled) as rotation vectors in the
    same frame."""

    x: np.ndarray
    y: np.ndarray
    kalman: np.ndarray
    cv: np.ndarray
    bar: np.ndarray


def head_rotvec(q_inv: Rotation, q_xyzw: np.ndarray) -> np.ndarray:
    return (q_inv * Rotation.from_quat(q_xyzw)).as_rotvec()


def block(trace: Trace, protocol: str, lat_s: float, history: str) -> Block:
    case = crossval.Case(trace, protocol, (lat_s,))
    tr = case.trace
    step_s = HISTORY_STEP_S if protocol == "online" else PAPER_STEP_MS / 1e3
    t, q, p = tr.t_s, tr.orientation_xyzw, tr.position_m
    k, _, q_true = case.targets[0]
    if history == "times":
        lags = [t[k] - j * HISTORY_STEP_S for j in range(1, HISTORY_N + 1)]
        first = np.searchsorted(t, t[k] - HISTORY_N * HISTORY_STEP_S, side="right") - 1
    else:
        n = int(round(HISTORY_N * HISTORY_STEP_S / step_s))
        lags = [k - j for j in range(1, n + 1)]
        first = k - n
    bad = (np.diff(t) > MAX_STEP_S) | (np.linalg.norm(np.diff(p, axis=0), axis=1) > MAX_JUMP_M)
    n_bad = np.concatenate([[0], np.cumsum(bad)])
    ok = (first >= 0) & (n_bad[k] == n_bad[np.maximum(first, 0)])
    k, q_true = k[ok], q_true[ok]
    lags = [lag[ok] for lag in lags]
    q_inv = Rotation.from_quat(q[k]).inv()
    q_inv_xyzw = q_inv.as_quat()
    feats = [head_rotvec(q_inv, KalmanPredictor().predict_trace_lats(tr, [lat_s])[0][1][k])]
    for lag in lags:
        p_then, q_then = interpolate(tr, lag) if history == "times" else (p[lag], q[lag])
        feats.append(head_rotvec(q_inv, q_then))
        feats.append(POSITION_SCALE * rotate(q_inv_xyzw, p_then - p[k]))
    feats.append(rotate(q_inv_xyzw, np.tile([0.0, 1.0, 0.0], (len(k), 1))))
    cv = head_rotvec(q_inv, ConstantVelocityPredictor().predict_trace_lats(tr, [lat_s])[0][1][k])
    if protocol == "online":
        bar = cv
    else:
        bar = head_rotvec(q_inv, KalmanPaperPredictor(dt_s=step_s).predict_trace_lats(tr, [lat_s])[0][1][k])
    return Block(np.concatenate(feats, axis=1), head_rotvec(q_inv, q_true), feats[0], cv, bar)


def angle_mae_deg(pred_rotvec: np.ndarray, true_rotvec: np.ndarray) -> float:
    rel = Rotation.from_rotvec(pred_rotvec).inv() * Rotation.from_rotvec(true_rotvec)
    return float(np.degrees(rel.magnitude()).mean())


def fit_l1(blocks: list[Block], iterations: int = 6) -> np.ndarray:
    """Least absolute rotation-vector error, every block weighing the same (IRLS)."""
    x = np.concatenate([b.x for b in blocks])
    y = np.concatenate([b.y for b in blocks])
    base = np.concatenate([np.full(len(b.y), 1.0 / len(b.y)) for b in blocks])
    w = base
    for _ in range(iterations):
        coef = np.linalg.solve(x.T @ (x * w[:, None]) + 1e-9 * np.eye(x.shape[1]), x.T @ (y * w[:, None]))
        w = base / np.maximum(np.linalg.norm(x @ coef - y, axis=1), 1e-4)
    return coef


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    crossval.add_trace_dir_argument(ap)
    ap.add_argument("--lat-ms", type=float, default=60.0)
    ap.add_argument("--history", choices=("times", "samples"), default="times")
    args = ap.parse_args(argv)
    t0 = time.time()
    try:
        traces = crossval.load_traces(args.trace_dir)
    except FileNotFoundError as exc:
        print(exc, file=sys.stderr)
        return 2
    data = {pr: [block(tr, pr, args.lat_ms / 1000, args.history) for tr in traces] for pr in PROTOCOLS}
    print(
        f"LAT {args.lat_ms:g} ms, history {args.history}, {len(traces)} traces, features built in "
        f"{time.time() - t0:.0f} s"
    )
    ref = {}
    for pr in PROTOCOLS:
        cv = np.mean([angle_mae_deg(b.cv, b.y) for b in data[pr]])
        kal = [angle_mae_deg(b.kalman, b.y) for b in data[pr]]
        bar = np.mean([angle_mae_deg(b.bar, b.y) for b in data[pr]])
        name, factor = BAR[pr]
        ref[pr] = (cv, kal, bar)
        n = sum(len(b.y) for b in data[pr])
        other = "" if name == "cv" else f"{name} {bar:.4f} deg, "
        print(
            f"{pr:>9}: cv {cv:.4f} deg, kalman {np.mean(kal):.4f} deg ({np.mean(kal) / cv:.3f}x cv), {other}"
            f"target {factor:.2f}x {name} = {factor * bar:.4f} deg, {n} predictions"
        )
    print("\nangle MAE (deg), each trace scored with the model fitted on the other traces; per trace / kalman:")
    width = {pr: data[pr][0].x.shape[1] for pr in PROTOCOLS}
    for fit_on in (("online",), ("resampled",), PROTOCOLS):
        # with --history samples the protocols have different numbers of lags: no joint or cross fit
        scored = [pr for pr in PROTOCOLS if all(width[f] == width[pr] for f in fit_on)]
        if not scored:
            print(f"fitted on {'+'.join(fit_on):>16}: not run (the protocols' features differ: {width})")
            continue
        scores = {pr: [] for pr in scored}
        for i, train in crossval.folds(len(traces)):
            coef = fit_l1([data[pr][j] for pr in fit_on for j in train])
            for pr in scored:
                b = data[pr][i]
                scores[pr].append(angle_mae_deg(b.x @ coef, b.y))
        for pr in scored:
            cv, kal, bar = ref[pr]
            m = float(np.mean(scores[pr]))
            per = " ".join(f"{s / k:.3f}" for s, k in zip(scores[pr], kal, strict=True))
            print(
                f"fitted on {'+'.join(fit_on):>16}, scored {pr:>9}: {m:.4f} deg = {m / bar:.3f}x {BAR[pr][0]}, "
                f"{m / np.mean(kal):.3f}x kalman | {per}"
            )
    print(f"\n{time.time() - t0:.0f} s in all")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
