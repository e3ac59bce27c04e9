"""Sessions per GPU: how many 640x480 @ 30 sessions a box of GPUs holds with ``vvcast serve --processes auto``.

    python -m benchmarks.gpu_check --sessions-per-gpu [--most 32] [--duration 20]
    python -m benchmarks.sessions_per_gpu [--most 32] [--duration 20]

It uses benchmarks/processes.py's run (``vvcast serve`` on 127.0.0.1, VP8 at 640x480 @ 30 with ``--no-adapt``, K
fake headsets replaying HoloLens traces at once on the same box) for K = 1, 2, ... until a session falls under
29 fps or its M2P p95 goes over 100 ms (or K reaches ``--most``). The most K that held, divided by the GPUs found
(server/web/box/gpus.py; auto runs at least one worker per GPU, each worker on one GPU round robin) is the sessions
per GPU. It only measures where GPUs are found: elsewhere it prints "not measured: no GPU" and exits 0.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: what a session must hold for its K to count: frames/s at least, M2P p95 (ms) at most
MIN_FPS, MAX_P95_MS = 29.0, 100.0


@dataclass(frozen=True)
class Step:
    """One K: the sessions' worst fps and M2P p95 (ms; None when a session failed), and whether all held."""

    sessions: int
    worst_fps: float | None
    worst_p95_ms: float | None
    held: bool


def judge(sessions: int, summaries: list[dict]) -> Step:
    """Whether every session of a run held MIN_FPS and MAX_P95_MS (a failed one, or one without numbers, did not)."""
    fps = [s.get("fps") for s in summaries]
    p95 = [(s.get("m2p_ms") or {}).get("p95") for s in summaries]
    if len(summaries) < sessions or any(v is None for v in fps + p95) or any("failed" in s for s in summaries):
        return Step(sessions, None, None, False)
    worst_fps, worst_p95 = min(fps), max(p95)
    return Step(sessions, worst_fps, worst_p95, worst_fps >= MIN_FPS and worst_p95 <= MAX_P95_MS)


def held_most(steps: list[Step]) -> int:
    """The largest K of the run of steps that held from K = 1 on (0 when the first did not)."""
    most = 0
    for step in steps:
        if not step.held:
            break
        most = step.sessions
    return most


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.sessions_per_gpu", description=__doc__.split("\n\n")[0])
    ap.add_argument("--most", type=int, default=32, help="largest K tried (default 32)")
    ap.add_argument("--duration", type=float, default=20.0, help="seconds each run replays (default 20)")
    args = ap.parse_args(argv)
    if args.most < 1 or args.duration <= 0:
        print("sessions_per_gpu: --most must be >= 1 and --duration > 0", file=sys.stderr)
        return 2
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    from server.web.box.gpus import find_gpus

    gpus = find_gpus()
    if not gpus:
        print("sessions per GPU: not measured: no GPU (nvidia-smi and /proc/driver/nvidia/gpus found none)")
        return 0
    from benchmarks.processes import run_once

    print(f"sessions per GPU: {len(gpus)} GPU(s): " + ", ".join(f"{g.index} {g.name}" for g in gpus))
    steps: list[Step] = []
    with tempfile.TemporaryDirectory(prefix="vvcast-gpu-sessions-") as tmp:
        work = Path(tmp)
        for k in range(1, args.most + 1):
            run = run_once("auto", k, args.duration, work, work / "serve.log")
            step = judge(k, run.sessions)
            steps.append(step)
            fps = "-" if step.worst_fps is None else f"{step.worst_fps:.1f}"
            p95 = "-" if step.worst_p95_ms is None else f"{step.worst_p95_ms:.0f}"
            print(f"  {k} sessions: worst {fps} fps, worst M2P p95 {p95} ms: {'held' if step.held else 'NOT held'}")
            if not step.held:
                break
    most = held_most(steps)
    print(
        f"sessions per GPU: {most} held on the box, {most / len(gpus):.1f} per GPU ({MIN_FPS:g} fps, p95 "
        f"<= {MAX_P95_MS:g} ms, 640x480 @ 30, headsets on the same box)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
