"""Cost of one online ``update`` + ``predict`` call of the ``cv`` and ``kalman`` predictors, as the live server
makes it (one measurement in, one pose out), on a real HoloLens trace.

    .venv/bin/python -m benchmarks.bench_predict [TRACE_CSV] [--repeat 3]        (from the repository root)

Prints a table of the median and 99th percentile per call in microseconds (each call timed on its own with
``time.perf_counter_ns``; every sample of the trace fed in order, the prediction 60 ms ahead), over ``--repeat``
passes after a warm-up pass. Also ``baseline`` and ``kalman-paper`` for scale.
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np

from predictor.registry import make_predictor
from predictor.traces.loader import load_trace

DEFAULT_TRACE = Path(__file__).resolve().parents[2] / "shared/traces/hololens/1.csv"


def time_calls(name: str, t: list[float], p: list[np.ndarray], q: list[np.ndarray], lat_s: float) -> np.ndarray:
    """Nanoseconds of each update + predict call over one pass of the trace."""
    predictor = make_predictor(name)
    out = np.empty(len(t), dtype=np.int64)
    clock = time.perf_counter_ns
    for k in range(len(t)):
        start = clock()
        predictor.update(t[k], p[k], q[k])
        predictor.predict(t[k] + lat_s)
        out[k] = clock() - start
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("trace", nargs="?", default=str(DEFAULT_TRACE))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--methods", nargs="+", default=["baseline", "cv", "kalman-paper", "kalman"])
    args = ap.parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trace = load_trace(args.trace)
    t = trace.t_s.tolist()
    p = list(trace.position_m)  # numpy rows, as the server hands them over
    q = list(trace.orientation_xyzw)
    print(f"trace {trace.name}: {len(t)} samples; one update + predict(t + 60 ms) per sample, {args.repeat} passes")
    print(f"{'method':<14}{'median us':>11}{'p99 us':>10}{'calls':>9}")
    for name in args.methods:
        time_calls(name, t, p, q, 0.06)  # warm-up
        ns = np.concatenate([time_calls(name, t, p, q, 0.06) for _ in range(args.repeat)])
        print(f"{name:<14}{np.median(ns) / 1e3:>11.1f}{np.percentile(ns, 99) / 1e3:>10.1f}{len(ns):>9}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
