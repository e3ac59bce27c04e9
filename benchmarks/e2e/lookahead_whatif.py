"""What-if for the look-ahead: would aiming each frame differently have lowered the registration error?

Takes `vvcast replay --json` outputs (with the trace they replayed) and re-runs the predictor offline on the
same poses, at the same client times, for every measured frame, predicting to:

- ``server``: the time the server aimed for (``target_t_ms``: the render start on the client clock + the
  session's estimate of render start -> shown; pose time + estimated M2P in runs made before that). This
  reproduces the live run (the "check" column: angle between this offline prediction and the pose the server rendered);
- ``per-frame``: the frame's encoder-input time plus a causal running median (last 60 frames) of
  encoder-input -> shown. It removes the pose's age at the render tick (0-17 ms with 60 Hz poses) from the
  look-ahead's error, as the server's own aim now does (from its render start, known before the render);
- ``oracle``: the exact shown time (a perfect latency estimate): the floor for this predictor.

and prints the mean registration error (deg, mm) of each, with ``baseline`` (the newest pose unchanged), and the
ratios to baseline. Usage:

    .venv/bin/python -m benchmarks.e2e.lookahead_whatif OUT/1-kalman.json ../shared/traces/hololens/1.csv
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections import deque
from pathlib import Path

import numpy as np

from headset.registration import geodesic_angle_deg, position_distance_m
from predictor.registry import make_predictor
from predictor.traces.loader import load_trace
from predictor.traces.sampling import interpolate


def whatif(result_path: Path, trace_path: Path, predictor_name: str | None) -> dict[str, tuple[float, float]]:
    data = json.loads(result_path.read_text())
    summary = data["summary"]
    name = predictor_name or summary["predictor"]
    trace = load_trace(trace_path)
    clock = summary["clock"]

    def client_ms(t_s: np.ndarray) -> np.ndarray:
        return clock["client_start_ms"] + (t_s - clock["trace_start_s"]) * 1000.0

    def trace_s(c_ms: np.ndarray) -> np.ndarray:
        return clock["trace_start_s"] + (np.asarray(c_ms) - clock["client_start_ms"]) / 1000.0

    lo, hi = summary["window_ms"]
    frames = sorted(
        (
            f
            for f in data["frames"]
            if f["angle_error_deg"] is not None and f["encoder_in_ms"] is not None and f["pose_seq"] is not None
        ),
        key=lambda f: f["encoder_in_ms"],
    )
    t_lo, t_hi = trace.t_s[0], trace.t_s[-1]
    # the replay sent samples from --start on, seq 1, 2, ... (docs/replay.md): seq k is sample i0 + k - 1
    i0 = int(np.searchsorted(trace.t_s, trace.t_s[0] + summary["start_s"]))
    sample_ms = client_ms(trace.t_s)
    predictor = make_predictor(name)
    fed = i0
    delivery: deque[float] = deque(maxlen=60)
    out: dict[str, list[tuple[float, float]]] = {k: [] for k in ("baseline", "server", "per-frame", "oracle")}
    check = []
    for f in sorted(frames, key=lambda f: f["pose_seq"]):
        last = i0 + f["pose_seq"] - 1
        while fed <= last:
            predictor.update(sample_ms[fed] / 1000.0, trace.position_m[fed], trace.orientation_xyzw[fed])
            fed += 1
        in_window = lo <= f["shown_ms"] <= hi
        est = statistics.median(delivery) if delivery else f["shown_ms"] - f["encoder_in_ms"]
        delivery.append(f["shown_ms"] - f["encoder_in_ms"])
        if not in_window:
            continue
        true_t = float(trace_s(f["shown_ms"]))
        if not t_lo <= true_t <= t_hi:
            continue
        true_pos, true_quat = (a[0] for a in interpolate(trace, np.array([true_t])))
        targets = {
            "server": f["target_t_ms"],
            "per-frame": f["encoder_in_ms"] + est,
            "oracle": f["shown_ms"],
        }
        for key, target_ms in targets.items():
            pose = predictor.predict(target_ms / 1000.0)
            out[key].append(
                (
                    float(geodesic_angle_deg(pose.orientation_xyzw, true_quat)),
                    float(position_distance_m(pose.position_m, true_pos)),
                )
            )
            if key == "server":
                check.append(float(geodesic_angle_deg(pose.orientation_xyzw, f["rendered_orientation_xyzw"])))
        out["baseline"].append(
            (
                float(geodesic_angle_deg(trace.orientation_xyzw[last], true_quat)),
                float(position_distance_m(trace.position_m[last], true_pos)),
            )
        )
    means = {k: (float(np.mean([a for a, _ in v])), float(np.mean([d for _, d in v]))) for k, v in out.items() if v}
    means["check"] = (float(np.median(check)) if check else float("nan"), float("nan"))
    return means


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("pairs", nargs="+", help="RESULT.json TRACE.csv [RESULT.json TRACE.csv ...]")
    parser.add_argument("--predictor", default=None, help="default: the one the run used")
    args = parser.parse_args(argv)
    if len(args.pairs) % 2:
        parser.error("give RESULT.json TRACE.csv pairs")
    print(f"{'run':>16} {'variant':>10} {'angle deg':>10} {'pos mm':>8} {'angle/base':>11} {'pos/base':>9}")
    for res, tr in zip(args.pairs[::2], args.pairs[1::2], strict=True):
        m = whatif(Path(res), Path(tr), args.predictor)
        base = m["baseline"]
        for key in ("baseline", "server", "per-frame", "oracle"):
            a, d = m[key]
            print(f"{Path(res).stem:>16} {key:>10} {a:10.3f} {d * 1000:8.2f} {a / base[0]:11.3f} {d / base[1]:9.3f}")
        print(f"{Path(res).stem:>16} {'check':>10} {m['check'][0]:10.4f}  (median deg, offline vs live prediction)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
