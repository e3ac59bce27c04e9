"""Fit ``kalman`` (with its online measurement-noise adaptation) on one headset's recordings and check it on the
other's: the cross-validation table of docs/predictors.md ("Cross-validation across headsets").

    .venv/bin/python -m benchmarks.fit_adaptive_kalman [--hololens DIR] [--eyenavgs DIR] [--only ...] [--quick]
        [--save DIR] [--load DIR...]

(the Quest fit with its 11 folds is the long one, docs/measurements.md; ``--only hololens --save D`` and
``--only quest louo --save D`` can run side by side, then ``--load D`` prints the table from the saved fits.)

What a fit chooses: the neck lever ``pivot_to_device_m`` (up and forward); per group of axes (position x/z,
position y, orientation about x/z, orientation about y) ``velocity_tau_s``, ``accel_tau_s`` and the jerk level;
per filter the two target lag-1 correlations of its innovations that the noise adaptation steers to, and the
adaptation's window and rate (predictor/noise_adaptation.py). Not fitted: the priors of the measurement noise (1 mm,
0.1 mrad: where every session starts, and the floor) and the physical limits (gap reset, jumps, horizon).

How: coordinate descent, one group after another, each on a grid (moved outwards, within bounds, when its best value
is on an edge); every candidate of a grid runs through predictor/kalman_batch.py, the production filter vectorised
over candidates (scored by predictor/kalman_scoring.py), online protocol, LAT 20-100 ms. A candidate's
score on a set of recordings is the mean over LATs of its MAE divided by ``cv``'s on the same recordings (position
for the lever and the position groups, geodesic angle for the orientation groups).

Rows of the table (each scored with the production predictor, online protocol, geodesic angle):

- ``HoloLens -> Quest``: fitted on the 10 HoloLens traces only (the motion model and lever are
  benchmarks/tune_kalman.py's fit on them; the adaptation is fitted here), scored on the 33 Quest Pro recordings;
- ``Quest -> HoloLens``: everything fitted on the 33 Quest recordings, scored on the HoloLens traces;
- ``Quest, leave one user out``: 11 folds; each user's three recordings (berlin, room, truck) scored with what was
  fitted on the other 10 users' 30 (every candidate runs once on every recording; each fold picks its own from the
  others, the other groups held at the all-user fit, as tune_kalman does);
- the fixed-noise filter (no adaptation) and ``cv`` for reference, and the shipped default (``KalmanParams()``).

Nothing is fitted per recording: the adaptation runs online inside each session, from the same starting point.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import time
import warnings
from pathlib import Path

import numpy as np

from predictor.kalman import KalmanParams, KalmanPredictor
from predictor.kalman_batch import FilterCandidate, batch_predictions
from predictor.kalman_scoring import ADAPTIVE_START as START
from predictor.kalman_scoring import (
    LATS_S,
    LEVER,
    Case,
    candidate_maes,
    params_from_json,
    params_to_json,
    production_maes,
    relative_score,
    with_group,
)
from predictor.noise_adaptation import NoiseAdaptation
from predictor.traces.loader import load_traces
from predictor.traces.types import Trace

SHARED = Path(__file__).resolve().parents[2] / "shared" / "traces"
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


# ---------------------------------------------------------------------------------------------------- search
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
    real trace, at every LAT: the largest difference (m or quaternion components). tests/predictor/
    test_kalman_batch.py checks the same step for step; this guards the run itself."""
    piece = trace.slice(0, 2200)
    params = START
    ref = KalmanPredictor(params).predict_trace_lats(piece, LATS_S)
    worst = 0.0
    for orientation in (False, True):
        q_pred = None if orientation else [q for _, q in ref]
        got = batch_predictions(
            [FilterCandidate.of(params, orientation)], piece, params, orientation, LATS_S, None, q_pred
        )
        worst = max(
            worst, *(np.max(np.abs(g[:, 0] - r[1 if orientation else 0])) for g, r in zip(got, ref, strict=True))
        )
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
        # on the HoloLens the motion model and the lever are benchmarks/tune_kalman.py's fit (on these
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
    print(row("fixed-noise kalman, HoloLens", summary(old, cases, holo)))
    print(row("fixed-noise kalman, Quest", summary(old, cases, quest)))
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
