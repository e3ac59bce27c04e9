"""Late frames: how many of a run's frames were shown well after the time the server predicted them for, and what
that did to the registration of the scored samples.

    .venv/bin/python -m benchmarks.late_frames RUN.json [...] [--late-ms 20]    # repo root

RUN.json is a ``vvcast replay --json`` run (``benchmarks.seen_grid`` and ``benchmarks.network`` write them). A frame
is late when it was shown more than ``--late-ms`` after its ``target_t_ms`` (the client time its pose was predicted
for: pose time + look-ahead): a rotation-reprojecting client then shows the head's translation over those ms as
misregistration. Per run: the frames after the warm-up that have a target, the share of them late, the seconds of
the window (from its first frame) with late frames, M2P p50 / p95; and, when the run was scored (``seen_frames``
and RUN.score/ beside it, read with the score's own checks: headset.score.runfile), the scored samples with content
that were late and the mean registration (px, over their eyes) of the late ones and of the others. A run or scoring
data that cannot be read is one line naming the file, and exit status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from headset.records import percentile
from headset.score.capture import score_folder
from headset.score.runfile import ScoreData, ScoreInputError, load_score_data

LATE_MS = 20.0


@dataclass(frozen=True)
class LateFrames:
    """One run's late frames (see the module docstring); registrations are None without a score."""

    frames: int
    late: int
    late_seconds: tuple[int, ...]
    m2p_p50_ms: float | None
    m2p_p95_ms: float | None
    samples: int = 0
    samples_late: int = 0
    reg_late_px: float | None = None
    reg_on_time_px: float | None = None

    @property
    def late_pct(self) -> float:
        return 100.0 * self.late / self.frames if self.frames else 0.0


def late_frames(run: dict[str, Any], score: ScoreData | None = None, late_ms: float = LATE_MS) -> LateFrames:
    """The late frames of a run's JSON object ``run``, its scored samples' from ``score`` when given."""
    shown = [f for f in run.get("frames", []) if not f.get("warmup") and f.get("target_t_ms") is not None]
    late = [f for f in shown if f["shown_ms"] - f["target_t_ms"] > late_ms]
    t0 = shown[0]["shown_ms"] if shown else 0.0
    seconds = tuple(sorted({int((f["shown_ms"] - t0) / 1000.0) for f in late}))
    m2p = [float(f["m2p_ms"]) for f in shown if f.get("m2p_ms") is not None]
    out = LateFrames(len(shown), len(late), seconds, percentile(m2p, 50), percentile(m2p, 95))
    if score is None or not run.get("seen_frames"):
        return out
    samples = {sample["picture"]: sample for sample in score.samples}
    reg_late, reg_on_time = [], []
    for seen in run["seen_frames"]:
        eyes = [e for e in seen.get("eyes", []) if e.get("content_px") and e.get("reg_px") is not None]
        sample = samples.get(seen.get("picture"))
        meta = None if sample is None else sample.get("meta")
        if not eyes or not isinstance(meta, dict) or not isinstance(meta.get("target_t_ms"), int | float):
            continue
        reg = statistics.fmean(e["reg_px"] for e in eyes)
        (reg_late if sample["display_ms"] - meta["target_t_ms"] > late_ms else reg_on_time).append(reg)
    return dataclasses.replace(
        out,
        samples=len(reg_late) + len(reg_on_time),
        samples_late=len(reg_late),
        reg_late_px=statistics.fmean(reg_late) if reg_late else None,
        reg_on_time_px=statistics.fmean(reg_on_time) if reg_on_time else None,
    )


def _fmt(value: float | None, spec: str = ".1f") -> str:
    return "-" if value is None else format(value, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="vvcast replay --json files")
    ap.add_argument(
        "--late-ms", type=float, default=LATE_MS, help=f"shown this long after the target (ms, {LATE_MS:g})"
    )
    args = ap.parse_args(argv)
    print(
        f"{'run':40s} {'frames':>6s} {'late':>5s} {'late %':>6s} {'m2p p50':>7s} {'p95':>5s} "
        f"{'samples':>7s} {'late':>4s} {'reg late':>8s} {'on time':>7s}  seconds with late frames"
    )
    for path in args.runs:
        try:
            run = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            print(f"benchmarks.late_frames: {path}: cannot read a run's JSON ({exc})")
            return 2
        try:
            score = load_score_data(path) if score_folder(path).is_dir() else None
        except ScoreInputError as exc:
            print(f"benchmarks.late_frames: {exc}")
            return 2
        r = late_frames(run, score, args.late_ms)
        print(
            f"{path.stem:40s} {r.frames:6d} {r.late:5d} {r.late_pct:6.1f} {_fmt(r.m2p_p50_ms, '.0f'):>7s} "
            f"{_fmt(r.m2p_p95_ms, '.0f'):>5s} {r.samples:7d} {r.samples_late:4d} {_fmt(r.reg_late_px):>8s} "
            f"{_fmt(r.reg_on_time_px):>7s}  {' '.join(str(s) for s in r.late_seconds) or '-'}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
