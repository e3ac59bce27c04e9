"""Experiment: a data-fitted residual correction on top of ``kalman``, scored by leave-one-trace-out.

    .venv/bin/python -m benchmarks.fit_kalman_residual [TRACE_DIR] [--mlp]        (from the repository root)

What is fitted: ridge regression (closed form, numpy) from nonlinear features of the ``kalman`` filter's state to
the residual of its prediction ``h`` seconds ahead: the rotation vector from kalman's predicted orientation to the
true one (rad) and the position error (m), both in the heading frame (world frame turned about the vertical +y so
that the head's forward direction has no x component; independent of where the user faces). Features: the
filter's angular velocity ``w`` (rad/s), angular acceleration ``alpha`` (rad/s^2) and linear velocity ``v`` (m/s)
in that frame, with ``w |w|``, ``w (w . alpha) / |w|``, ``tanh(w / 1 rad/s)``, ``v |v|``, ``w x v``, each times ``h``
and ``h^2`` (one model for every look-ahead, no constant: a zero state gives a zero correction). Rate-independent:
built from the filter's state, not from sample counts.

Data: traces 1-10 in both protocols (online on the raw samples, resampled to 5 ms as the paper does), LAT 20, 40,
60, 80, 100 ms, every (trace, protocol) block weighted equally. Leave-one-trace-out: for each held-out trace the
ridge penalty is chosen by an inner leave-one-trace-out over the other nine, the model fitted on those nine and
scored on the held-out trace with the exact geodesic angle / Euclidean position error. Prints per-fold and mean
MAE at every LAT for ``kalman`` and ``kalman + correction`` in both protocols.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from benchmarks import crossval
from benchmarks.crossval import LATS_S, PROTOCOLS
from predictor import quaternion as quat
from predictor.kalman import KalmanPredictor

LAMBDAS = tuple(10.0**e for e in np.arange(-3.0, 4.01, 0.5))
HISTORY_S = (0.025, 0.05, 0.1, 0.15, 0.2)


def heading_cs(q_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of the heading (yaw about +y) of the head's forward (+z) direction, per row (quaternions x, y, z,
    w)."""
    forward = quat.to_matrix(q_xyzw)[:, :, 2]  # the head's +z in the world: the rotation matrix's third column
    fx, fz = forward[:, 0], forward[:, 2]
    n = np.hypot(fx, fz)
    ok = n > 1e-9
    c = np.where(ok, fz / np.where(ok, n, 1.0), 1.0)
    s = np.where(ok, fx / np.where(ok, n, 1.0), 0.0)
    return c, s


def to_heading(v: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    return np.stack([c * v[:, 0] - s * v[:, 2], v[:, 1], s * v[:, 0] + c * v[:, 2]], axis=1)


def from_heading(v: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    return np.stack([c * v[:, 0] + s * v[:, 2], v[:, 1], -s * v[:, 0] + c * v[:, 2]], axis=1)


def base_features(states: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-sample feature vectors (before the products with h) for rotation and position, and the heading."""
    c, s = heading_cs(states["q_xyzw"])
    w = to_heading(states["w"], c, s)
    a = to_heading(states["alpha"], c, s)
    v = to_heading(states["vel"], c, s)
    nw = np.linalg.norm(w, axis=1, keepdims=True)
    nv = np.linalg.norm(v, axis=1, keepdims=True)
    wa = np.sum(w * a, axis=1, keepdims=True) / (nw + 1e-3)
    rot = np.concatenate([w, 0.01 * a, w * nw, 0.01 * w * wa, np.tanh(w), v], axis=1)
    pos = np.concatenate([v, v * nv, w, np.cross(w, v), 0.01 * a], axis=1)
    return rot, pos, c, s


def with_h(f: np.ndarray, h: float) -> np.ndarray:
    return np.concatenate([h * f, h * h * f / 0.1], axis=1)


def history_times(t: np.ndarray) -> list[tuple[float, np.ndarray]]:
    """For each look-back ``d`` in HISTORY_S (s): the times ``t - d`` (s), held at the last reset (a time step
    over 0.25 s, as the filter's gap reset) so that no history reaches across a gap."""
    reset = np.concatenate([[True], np.diff(t) > 0.25])
    t_reset = t[np.maximum.accumulate(np.where(reset, np.arange(len(t)), 0))]
    return [(d, np.maximum(t - d, t_reset)) for d in HISTORY_S]


def history_features(tr, q_state: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Mean angular velocity (rad/s, heading frame) from the measured orientation ``d`` seconds ago (SLERP
    between the two past samples around it: causal; held at the last reset) to the filter's orientation, for each
    ``d`` in HISTORY_S."""
    t = tr.t_s
    out = []
    for d, tq in history_times(t):
        q_then = quat.slerp(t, tr.orientation_xyzw, tq)
        rv = (Rotation.from_quat(q_state) * Rotation.from_quat(q_then).inv()).as_rotvec()
        out.append(to_heading(rv, c, s) / d)
    return np.concatenate(out, axis=1)


def position_history(tr, p_state: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Mean linear velocity (m/s, heading frame) from the measured position ``d`` seconds ago (linear
    interpolation between past samples: causal; held at the last reset) to the filter's, for each HISTORY_S."""
    t = tr.t_s
    out = []
    for d, tq in history_times(t):
        p_then = np.column_stack([np.interp(tq, t, tr.position_m[:, i]) for i in range(3)])
        out.append(to_heading(p_state - p_then, c, s) / d)
    return np.concatenate(out, axis=1)


class Block:
    """One trace in one protocol: features and residual targets (heading frame) at every LAT."""

    def __init__(self, case: crossval.Case) -> None:
        tr = case.trace
        kp = KalmanPredictor()
        states = kp.filter_states(tr)
        rot_f, pos_f, c, s = base_features(states)
        hist = history_features(tr, states["q_xyzw"], c, s)
        lin_hist = position_history(tr, states["pos"], c, s)
        self.xh = []
        self.xr, self.yr, self.xp, self.yp, self.q_true, self.q_pred, self.c, self.s = ([] for _ in range(8))
        self.xm = []
        for lat, (k, p_true, q_true) in zip(LATS_S, case.targets, strict=True):
            p_pred, q_pred = kp.predict_from_states(states, lat)
            p_pred, q_pred = p_pred[k], q_pred[k]
            r_world = (Rotation.from_quat(q_true) * Rotation.from_quat(q_pred).inv()).as_rotvec()
            ck, sk = c[k], s[k]
            self.xr.append(with_h(rot_f[k], lat))
            self.xh.append(with_h(np.concatenate([rot_f[k], hist[k], lin_hist[k]], axis=1), lat))
            self.xm.append(np.concatenate([rot_f[k][:, :15], hist[k], np.full((len(k), 1), lat / 0.1)], axis=1))
            self.yr.append(to_heading(r_world, ck, sk))
            self.xp.append(with_h(pos_f[k], lat))
            self.yp.append(to_heading(p_true - p_pred, ck, sk))
            self.q_true.append(q_true)
            self.q_pred.append(q_pred)
            self.c.append(ck)
            self.s.append(sk)
        w = 1.0 / sum(len(x) for x in self.xr)
        self.grams = {
            "rot": (w * sum(x.T @ x for x in self.xr), w * sum(x.T @ y for x, y in zip(self.xr, self.yr, strict=True))),
            "rothist": (
                w * sum(x.T @ x for x in self.xh),
                w * sum(x.T @ y for x, y in zip(self.xh, self.yr, strict=True)),
            ),
            "pos": (w * sum(x.T @ x for x in self.xp), w * sum(x.T @ y for x, y in zip(self.xp, self.yp, strict=True))),
        }

    def errors(self, kind: str, coef: np.ndarray | None) -> list[float]:
        """MAE per LAT (deg for rot, mm for pos) with the correction ``coef`` (None: plain kalman)."""
        out = []
        for j in range(len(LATS_S)):
            if kind in ("rot", "rothist"):
                x = self.xr[j] if kind == "rot" else self.xh[j]
                corr = np.zeros_like(self.yr[j]) if coef is None else x @ coef
                cw = from_heading(corr, self.c[j], self.s[j])
                q = (Rotation.from_rotvec(cw) * Rotation.from_quat(self.q_pred[j])).as_quat()
                out.append(float(np.degrees(np.mean(quat.geodesic_angle_rad(q, self.q_true[j], assume_unit=True)))))
            else:
                corr = np.zeros_like(self.yp[j]) if coef is None else self.xp[j] @ coef
                out.append(float(1e3 * np.mean(np.linalg.norm(self.yp[j] - corr, axis=1))))
        return out

    def max_angle(self, coef: np.ndarray | None) -> list[float]:
        out = []
        for j in range(len(LATS_S)):
            corr = np.zeros_like(self.yr[j]) if coef is None else self.xr[j] @ coef
            cw = from_heading(corr, self.c[j], self.s[j])
            q = (Rotation.from_rotvec(cw) * Rotation.from_quat(self.q_pred[j])).as_quat()
            out.append(float(np.degrees(np.max(quat.geodesic_angle_rad(q, self.q_true[j], assume_unit=True)))))
        return out


class Mlp:
    """Residual rotation (heading frame, rad) = h * (W2 tanh(W1 x + b1) + b2); smooth-L1 loss, weight decay."""

    def __init__(self, n_in: int, n_hidden: int, decay: float) -> None:
        self.n_in, self.n_hidden, self.decay = n_in, n_hidden, decay
        self.theta: np.ndarray | None = None

    def unpack(self, th: np.ndarray):
        i, hd = self.n_in, self.n_hidden
        w1 = th[: i * hd].reshape(i, hd)
        b1 = th[i * hd : i * hd + hd]
        w2 = th[i * hd + hd : i * hd + hd + hd * 3].reshape(hd, 3)
        b2 = th[i * hd + hd + hd * 3 :]
        return w1, b1, w2, b2

    def loss(self, th, x, y, h, wt):
        w1, b1, w2, b2 = self.unpack(th)
        a = np.tanh(x @ w1 + b1)
        out = h[:, None] * (a @ w2 + b2)
        e = out - y
        n = np.sqrt(np.sum(e * e, axis=1) + 1e-10)
        loss = float(np.sum(wt * n)) + self.decay * float(th @ th)
        g_out = (wt / n)[:, None] * e * h[:, None]
        g_w2 = a.T @ g_out
        g_b2 = g_out.sum(axis=0)
        g_a = (g_out @ w2.T) * (1 - a * a)
        g_w1 = x.T @ g_a
        g_b1 = g_a.sum(axis=0)
        grad = np.concatenate([g_w1.ravel(), g_b1, g_w2.ravel(), g_b2]) + 2 * self.decay * th
        return loss, grad

    def fit(self, x, y, h, wt, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        n = self.n_in * self.n_hidden + self.n_hidden * 4 + 3
        th = rng.normal(0, 0.1, n)
        th[self.n_in * self.n_hidden + self.n_hidden :] = 0.0
        res = minimize(self.loss, th, args=(x, y, h, wt), jac=True, method="L-BFGS-B", options={"maxiter": 400})
        self.theta = res.x

    def __call__(self, x, h):
        w1, b1, w2, b2 = self.unpack(self.theta)
        return h[:, None] * (np.tanh(x @ w1 + b1) @ w2 + b2)


def run_mlp(blocks: dict[str, list[Block]], decay: float, n_hidden: int, per_block: int) -> None:
    rng = np.random.default_rng(1)
    sample = {}
    for name, bs in blocks.items():
        for pi, b in enumerate(bs):
            x = np.concatenate(b.xm)
            y = np.concatenate(b.yr)
            pick = rng.choice(len(x), size=min(per_block, len(x)), replace=False)
            sample[(name, pi)] = (x[pick], y[pick])
    rows = {p: ([], []) for p in PROTOCOLS}
    names = list(blocks)
    for held_index, train in crossval.folds(len(names)):
        held = names[held_index]
        keys = [(names[i], pi) for i in train for pi in range(len(PROTOCOLS))]
        x = np.concatenate([sample[k][0] for k in keys])
        y = np.concatenate([sample[k][1] for k in keys])
        scale = np.sqrt(np.mean(x * x, axis=0)) + 1e-12
        xs = x / scale
        h = x[:, -1] * 0.1
        model = Mlp(x.shape[1], n_hidden, decay)
        model.fit(xs, y, h, np.full(len(x), 1.0 / len(x)))
        for pi, p in enumerate(PROTOCOLS):
            b = blocks[held][pi]
            base, corr = [], []
            for j in range(len(LATS_S)):
                for coef, out in ((None, base), (model, corr)):
                    c = np.zeros_like(b.yr[j]) if coef is None else model(b.xm[j] / scale, b.xm[j][:, -1] * 0.1)
                    cw = from_heading(c, b.c[j], b.s[j])
                    q = (Rotation.from_rotvec(cw) * Rotation.from_quat(b.q_pred[j])).as_quat()
                    out.append(float(np.degrees(np.mean(quat.geodesic_angle_rad(q, b.q_true[j], assume_unit=True)))))
            rows[p][0].append(base)
            rows[p][1].append(corr)
            print(
                f"mlp decay={decay:g} fold {held:>2} {p:<9} "
                + " ".join(f"{x:.3f}->{y:.3f}" for x, y in zip(base, corr, strict=True)),
                flush=True,
            )
    for p in PROTOCOLS:
        b = np.mean(rows[p][0], axis=0)
        c = np.mean(rows[p][1], axis=0)
        print(
            f"mlp decay={decay:g} MEAN {p:<9} deg "
            + " ".join(f"{x:.3f}->{y:.3f} ({y / x:.3f})" for x, y in zip(b, c, strict=True)),
            flush=True,
        )


def solve(blocks: list[Block], kind: str, lam: float) -> np.ndarray:
    g = sum(b.grams[kind][0] for b in blocks)
    r = sum(b.grams[kind][1] for b in blocks)
    scale = np.sqrt(np.diag(g)) + 1e-300
    gs = g / np.outer(scale, scale)
    coef = np.linalg.solve(gs + lam * 1e-3 * np.eye(len(g)), r / scale[:, None])
    return coef / scale[:, None]


def residual_sse(blocks: list[Block], kind: str, coef: np.ndarray) -> float:
    """Weighted squared residual of ``coef`` on ``blocks`` from the Gram matrices (no data pass)."""
    tot = 0.0
    for b in blocks:
        g, r = b.grams[kind]
        tot += float(np.trace(coef.T @ g @ coef) - 2.0 * np.trace(coef.T @ r))
    return tot


def pick_lambda(train: dict[str, list[Block]], kind: str) -> float:
    names = list(train)
    best = None
    for lam in LAMBDAS:
        score = 0.0
        for held, inner_traces in crossval.folds(len(names)):
            inner = [b for i in inner_traces for b in train[names[i]]]
            score += residual_sse(train[names[held]], kind, solve(inner, kind, lam))
        if best is None or score < best[0]:
            best = (score, lam)
    return best[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    crossval.add_trace_dir_argument(ap)
    ap.add_argument("--mlp", action="store_true", help="step 2: the MLP on state + history features")
    ap.add_argument("--decay", type=float, nargs="+", default=[1e-4])
    ap.add_argument("--hidden", type=int, default=24)
    ap.add_argument("--per-block", type=int, default=6000, help="training rows drawn per (trace, protocol)")
    args = ap.parse_args(argv)
    start = time.perf_counter()
    try:
        traces = crossval.load_traces(args.trace_dir)
    except FileNotFoundError as exc:
        print(exc, file=sys.stderr)
        return 2
    blocks = {trace.name: [Block(crossval.Case(trace, p)) for p in PROTOCOLS] for trace in traces}
    names = list(blocks)
    print(f"data: {time.perf_counter() - start:.1f} s")
    if args.mlp:
        for decay in args.decay:
            run_mlp(blocks, decay, args.hidden, args.per_block)
        print(f"total: {time.perf_counter() - start:.1f} s")
        return 0
    for kind, unit in (("rot", "deg"), ("rothist", "deg"), ("pos", "mm")):
        rows = {p: ([], []) for p in PROTOCOLS}
        for held_index, train_traces in crossval.folds(len(names)):
            held = names[held_index]
            train = {names[i]: blocks[names[i]] for i in train_traces}
            lam = pick_lambda(train, kind)
            coef = solve([b for bs in train.values() for b in bs], kind, lam)
            for pi, p in enumerate(PROTOCOLS):
                base = blocks[held][pi].errors(kind, None)
                corr = blocks[held][pi].errors(kind, coef)
                rows[p][0].append(base)
                rows[p][1].append(corr)
                print(
                    f"{kind} fold {held:>2} lam={lam:<8.3g} {p:<9} "
                    + " ".join(f"{b:.3f}->{c:.3f}" for b, c in zip(base, corr, strict=True))
                )
        for p in PROTOCOLS:
            b = np.mean(rows[p][0], axis=0)
            c = np.mean(rows[p][1], axis=0)
            print(
                f"{kind} MEAN {p:<9} {unit} "
                + " ".join(f"{x:.3f}->{y:.3f} ({y / x:.3f})" for x, y in zip(b, c, strict=True))
            )
    print(f"total: {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
