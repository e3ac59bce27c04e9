"""Benchmark `vvcast eval` and the online predictors on the real HoloLens traces (../shared/traces/hololens).

Prints medians over repeats of:
1. the whole ``vvcast eval --no-figures`` of 3 methods x 5 LATs x 10 traces, as a fresh process (wall and
   CPU time);
2. its stages in-process: load + resample, each method's predictions, the metrics;
3. one online ``update`` + ``predict`` call of each predictor on raw 60 Hz samples (median and p99,
   microseconds).

Usage (from the repository root): .venv/bin/python -m benchmarks.bench_eval [--traces DIR] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
DEFAULT_TRACES = REPO.parent / "shared" / "traces" / "hololens"
METHODS = ["baseline", "kalman-paper", "autoreg"]
LATS = [20, 40, 60, 80, 100]


def _cli_run(traces: Path) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as out:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "server.cli", "eval", str(traces)] + ["--out", out, "--no-figures", "--quiet"],
            check=True,
            cwd=REPO,
        )
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


class _Clock:
    """Wall and CPU seconds of a block, recorded under ``name``."""

    def __init__(self, times: dict[str, tuple[float, float]], name: str) -> None:
        self.times, self.name = times, name

    def __enter__(self) -> None:
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def __exit__(self, *exc: object) -> None:
        self.times[self.name] = (time.perf_counter() - self.wall, time.process_time() - self.cpu)


def _stages(traces: Path) -> dict[str, tuple[float, float]]:
    from predictor.autoreg import fit_autoreg
    from predictor.evaluation.evaluate import _options, _predict_all, _score
    from predictor.registry import make_predictor
    from predictor.resample import resample_paper
    from predictor.traces.loader import load_traces

    times: dict[str, tuple[float, float]] = {}
    with _Clock(times, "load + resample (10 traces)"):
        raw = load_traces([traces])
        prepared = {k: resample_paper(v) for k, v in raw.items()}
    with _Clock(times, "autoreg fit (7 components)"):
        model = fit_autoreg(prepared["3"])
    preds = {}
    for method in METHODS:
        with _Clock(times, f"predict {method} (10 traces x 5 LATs)"):
            for name, trace in prepared.items():
                p = make_predictor(method, **_options(method, "resampled", 5.0, model))
                preds[method, name] = _predict_all(p, trace, [x / 1e3 for x in LATS])
    with _Clock(times, "metrics (150 runs)"):
        for (_method, name), per_lat in preds.items():
            for lat, pred in zip(LATS, per_lat, strict=True):
                _score("resampled", prepared[name], lat, 5.0, pred, "geodesic", 0.1)
    return times


def _online_calls(traces: Path, names: list[str]) -> dict[str, tuple[float, float]]:
    from predictor.registry import make_predictor
    from predictor.traces.loader import load_trace

    raw = load_trace(traces / "1.csv")
    out = {}
    for name in names:
        options = {"train_trace": traces / "3.csv"} if name == "autoreg" else {}
        try:
            pred = make_predictor(name, **options)
        except ValueError as exc:  # a predictor whose module is not there yet
            print(f"skipping {name}: {exc}", file=sys.stderr)
            continue
        samples = []
        for k in range(len(raw)):
            t = float(raw.t_s[k])
            pos = raw.position_m[k]
            q = raw.orientation_xyzw[k]
            t0 = time.perf_counter_ns()
            pred.update(t, pos, q)
            pred.predict(t + 0.06)
            samples.append(time.perf_counter_ns() - t0)
        us = np.array(samples[50:]) / 1e3
        out[name] = (float(np.median(us)), float(np.percentile(us, 99)))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--traces", type=Path, default=DEFAULT_TRACES)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    if not args.traces.is_dir():
        print(f"no traces at {args.traces} (../shared is absent)", file=sys.stderr)
        return 2

    cli = [_cli_run(args.traces) for _ in range(args.repeats)]
    stages = [_stages(args.traces) for _ in range(args.repeats)]
    online = _online_calls(args.traces, ["baseline", "kalman-paper", "autoreg", "cv", "kalman"])

    load = os.getloadavg()[0]
    print(f"machine: {os.cpu_count()} cores, load average {load:.1f}; medians of {args.repeats} runs")
    print(f"{'stage':<48}{'wall s':>10}{'CPU s':>10}")
    wall, cpu = np.median([c[0] for c in cli]), np.median([c[1] for c in cli])
    print(f"{'vvcast eval --no-figures (fresh process)':<48}{wall:>10.3f}{cpu:>10.3f}")
    for key in stages[0]:
        wall = np.median([s[key][0] for s in stages])
        cpu = np.median([s[key][1] for s in stages])
        print(f"{'  ' + key:<48}{wall:>10.3f}{cpu:>10.3f}")
    print()
    print(f"{'online update + predict (trace 1, 60 Hz)':<48}{'median us':>10}{'p99 us':>10}")
    for name, (med, p99) in online.items():
        print(f"{'  ' + name:<48}{med:>10.1f}{p99:>10.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
