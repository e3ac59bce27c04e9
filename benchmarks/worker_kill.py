"""A worker of ``vvcast serve --processes N`` killed under K sessions: how soon its headsets stream again,
and whether the other workers' sessions noticed.

    python -m benchmarks.worker_kill [--sessions 4] [--processes 2] [--kill-at 15] [--duration 40] [--runs 1]

Each run starts ``vvcast serve --processes N`` (640x480 @ 30 fps, VP8, ``--no-adapt``, no sound, as
benchmarks/processes.py) and K ``vvcast replay --reconnect --json`` processes of HoloLens traces 1..K; ``--kill-at``
seconds in, it reads the front's ``/readyz``, SIGKILLs the worker with the most sessions (the front restarts it) and
notes when (CLOCK_MONOTONIC ms, the replays' own clock). From the replays' records: for each headset that lost its
session, the time from the kill to the first frame shown in its new session; for each other headset, its largest
gap between shown frames from 2 s before the kill to 8 s after. Targets: every headset of the killed worker
streaming again within 5 s; no gap over 300 ms for the others.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from dataclasses import dataclass
from pathlib import Path

from benchmarks.processes import STREAM, TRACES, _ready, stop
from headset.network_faults import free_port

BACK_WITHIN_S = 5.0
OTHERS_GAP_MS = 300.0
WINDOW_MS = (-2000.0, 8000.0)  # around the kill: where the other headsets' gaps are looked for


@dataclass(frozen=True)
class Headset:
    """One headset of a run: whether it lost its session to the kill, and what the records say."""

    trace: int
    lost: bool
    back_ms: float | None  # kill -> first frame of its new session (lost headsets)
    gap_ms: float | None  # largest gap around the kill (the others)
    fps: float | None


def _now_ms() -> float:
    return time.monotonic() * 1000.0


def _workers(url: str) -> list[dict]:
    with urllib.request.urlopen(url + "/readyz", timeout=2) as r:
        return json.loads(r.read()).get("workers") or []


def headset_result(trace: int, data: dict, kill_ms: float) -> Headset:
    """What the replay ``data`` (its JSON) says of the kill at ``kill_ms``."""
    summary = data["summary"]
    lost = any(r.get("lost_ms", -1.0) >= kill_ms - 1000.0 for r in summary.get("reconnects") or [])
    frames = sorted(data["frames"], key=lambda f: f["shown_ms"])
    back = gap = None
    if lost:
        first_session = frames[0]["session"] if frames else None
        later = [f["shown_ms"] for f in frames if f["shown_ms"] > kill_ms and f["session"] != first_session]
        back = (min(later) - kill_ms) if later else None
    else:
        lo, hi = kill_ms + WINDOW_MS[0], kill_ms + WINDOW_MS[1]
        times = [f["shown_ms"] for f in frames if lo <= f["shown_ms"] <= hi]
        gap = max((b - a for a, b in zip(times, times[1:], strict=False)), default=None)
    return Headset(trace, lost, back, gap, summary.get("fps"))


def run_once(sessions: int, processes: int, kill_at_s: float, duration_s: float, work: Path) -> list[Headset]:
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    serve = [sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--fps", "30", *STREAM, "--no-audio"]
    serve += ["--processes", str(processes), "--max-sessions", str(max(8, sessions)), "--log-level", "warning"]
    log = work / "serve.log"
    server = subprocess.Popen(serve, stdout=log.open("ab"), stderr=subprocess.STDOUT)
    try:
        _ready(url, server)
        outs = [work / f"k{i}-{time.monotonic_ns()}.json" for i in range(sessions)]
        replays = [
            subprocess.Popen(
                [sys.executable, "-m", "server.cli", "replay", str(TRACES / f"{i % 10 + 1}.csv"), "--url", url]
                + ["--fps", "30", *STREAM, "--reconnect", "--duration", str(duration_s), "--json", str(out)]
                + ["--quiet"],
                stdout=subprocess.DEVNULL,
                stderr=log.open("ab"),
            )
            for i, out in enumerate(outs)
        ]
        time.sleep(kill_at_s)
        victim = max(_workers(url), key=lambda w: (w.get("sessions") or 0, -w["worker"]))
        kill_ms = _now_ms()
        os.kill(victim["pid"], signal.SIGKILL)
        print(f"killed worker {victim['worker']} (pid {victim['pid']}, {victim.get('sessions')} sessions)")
        for p in replays:
            p.wait()
        results = []
        for i, out in enumerate(outs):
            if not out.exists():
                results.append(Headset(i % 10 + 1, True, None, None, None))
                continue
            results.append(headset_result(i % 10 + 1, json.loads(out.read_text()), kill_ms))
        return results
    finally:
        stop(server)


def report(results: list[Headset]) -> bool:
    """Print the run's table and verdicts; True when both targets held."""
    print("| headset (trace) | on the killed worker | back after the kill ms | largest gap around it ms | fps |")
    print("| --- | --- | --- | --- | --- |")
    for h in results:
        back = "-" if h.back_ms is None else f"{h.back_ms:.0f}"
        gap = "-" if h.gap_ms is None else f"{h.gap_ms:.0f}"
        fps = "-" if h.fps is None else f"{h.fps:.1f}"
        print(
            f"| {h.trace} | {'yes' if h.lost else 'no'} | {back if h.lost else ''} | {'' if h.lost else gap} | {fps} |"
        )
    lost = [h for h in results if h.lost]
    others = [h for h in results if not h.lost]
    back_ok = bool(lost) and all(h.back_ms is not None and h.back_ms <= BACK_WITHIN_S * 1000 for h in lost)
    gaps_ok = all(h.gap_ms is not None and h.gap_ms <= OTHERS_GAP_MS for h in others)
    slowest = max((h.back_ms or float("inf") for h in lost), default=None)
    print(
        f"{'PASS' if back_ok else 'FAIL'}  the killed worker's {len(lost)} headset(s) back within {BACK_WITHIN_S:g} s"
        f" (slowest {slowest if slowest is None else f'{slowest:.0f} ms'})"
    )
    worst = max((h.gap_ms or float("inf") for h in others), default=None)
    print(
        f"{'PASS' if gaps_ok else 'FAIL'}  the other {len(others)} headset(s): no gap over {OTHERS_GAP_MS:g} ms"
        f" (largest {worst if worst is None else f'{worst:.0f} ms'})"
    )
    return back_ok and gaps_ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.worker_kill", description=__doc__.split("\n\n")[0])
    ap.add_argument("--sessions", type=int, default=4, help="fake headsets (default 4)")
    ap.add_argument("--processes", type=int, default=2, help="the box's workers (default 2)")
    ap.add_argument("--kill-at", type=float, default=15.0, help="seconds into the replays (default 15)")
    ap.add_argument("--duration", type=float, default=40.0, help="seconds each replay runs (default 40)")
    ap.add_argument("--runs", type=int, default=1, help="runs (default 1)")
    ap.add_argument("--keep", type=Path, default=None, help="keep the serve log and the replays' JSON here")
    args = ap.parse_args(argv)
    if args.processes < 2 or args.sessions < 2 or not 0 < args.kill_at < args.duration - 8:
        ap.error("--processes and --sessions must be >= 2, and --kill-at inside the run with 8 s after it")
    if not TRACES.is_dir():
        print(f"python -m benchmarks.worker_kill: error: no HoloLens traces at {TRACES}", file=sys.stderr)
        return 2
    held = 0
    where = tempfile.TemporaryDirectory(prefix="vvcast-worker-kill-") if args.keep is None else None
    with where or contextlib.nullcontext(str(args.keep)) as tmp:
        Path(tmp).mkdir(parents=True, exist_ok=True)
        for n in range(args.runs):
            print(f"run {n + 1}: {args.sessions} sessions, --processes {args.processes}, load {os.getloadavg()}")
            held += report(run_once(args.sessions, args.processes, args.kill_at, args.duration, Path(tmp)))
    print(f"\n{held} of {args.runs} run(s) held both targets")
    return 0 if held == args.runs else 1


if __name__ == "__main__":
    sys.exit(main())
