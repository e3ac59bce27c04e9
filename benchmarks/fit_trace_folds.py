"""The HoloLens leave-one-trace-out parameters of ``kalman`` that tests/predictor/test_kalman_targets.py scores: for
each of traces 1-10, the noise adaptation fitted on the other nine (benchmarks/fit_adaptive_kalman.py's fit, its
adaptation groups), on top of a motion model and lever; and the all-trace fit, the shipped defaults' procedure.

    .venv/bin/python -m benchmarks.fit_trace_folds OUT.json [--tuned TUNED.json] [--hololens DIR] [--quick]

``--tuned``: each fold's own motion model and lever, fitted without its trace (``python -m benchmarks.tune_kalman
--save-folds TUNED.json``); without it, and for a fold that chose the all-trace fit, a fold starts from the
``KalmanParams`` defaults (which hold the all-trace fit).
Folds that start from the same parameters are fitted together, the others held at the last fold's fit (the
all-trace fold's, where it is among them), as fit_adaptive_kalman fits its folds. OUT holds ``{"folds": {trace:
params}, "all": params}`` (predictor.kalman_scoring.params_to_json).
"""

from __future__ import annotations

import argparse
import json
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from benchmarks.fit_adaptive_kalman import ADAPTATION_GROUPS, SHARED, START, fit
from predictor.kalman import KalmanParams
from predictor.kalman_scoring import Case, params_from_json, params_to_json
from predictor.traces.loader import load_traces


def trace_folds(cases: list[Case], tuned: dict | None, quick: bool, rounds: int) -> dict:
    """``{"folds": {trace: params}, "all": params}`` as JSON values, for the HoloLens ``cases`` (see the module
    docstring); ``tuned``: tune_kalman's ``--save-folds`` content, or None."""
    if tuned is None:
        tuned = {"folds": {c.trace.name: params_to_json(START) for c in cases}, "all": params_to_json(START)}
    all_tuned = params_from_json(tuned["all"])

    def start_of(p: KalmanParams) -> KalmanParams:
        # a fold that chose the all-trace fit starts from the defaults, which hold that fit (as written there:
        # jerk_psd to 4 digits)
        return START if p == all_tuned else replace(p, pos_noise=START.pos_noise, rot_noise=START.rot_noise)

    names = [c.trace.name for c in cases]
    by_start: dict[KalmanParams, list[int | None]] = {}
    for i, name in enumerate(names):
        by_start.setdefault(start_of(params_from_json(tuned["folds"][name])), []).append(i)
    by_start.setdefault(START, []).append(None)  # the all-trace fold last: the others are held at its fit
    folds: dict[str, dict] = {}
    result: dict = {}
    for start, held in by_start.items():
        train = [np.array([j for j in range(len(cases)) if j != i]) for i in held]
        print(f"fitting the adaptation for {', '.join('all' if i is None else names[i] for i in held)}", flush=True)
        for i, params in zip(held, fit(cases, train, quick, rounds, ADAPTATION_GROUPS, start=start), strict=True):
            if i is None:
                result["all"] = params_to_json(params)
            else:
                folds[names[i]] = params_to_json(params)
    result["folds"] = {name: folds[name] for name in names}
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path, help="the JSON file to write")
    ap.add_argument("--tuned", type=Path, default=None, help="benchmarks.tune_kalman --save-folds output")
    ap.add_argument("--hololens", type=Path, default=SHARED / "hololens")
    ap.add_argument("--quick", action="store_true", help="small grids (a smoke run)")
    args = ap.parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the short last lines of the recordings
        traces = load_traces([args.hololens / f"{i}.csv" for i in range(1, 11)])
    cases = [Case.of(t, "hololens") for t in traces.values()]
    tuned = json.loads(args.tuned.read_text()) if args.tuned else None
    result = trace_folds(cases, tuned, args.quick, 1)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    same = result["all"] == params_to_json(KalmanParams())
    print(f"wrote {args.out}; the all-trace fit is {'' if same else 'NOT '}the shipped default")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
