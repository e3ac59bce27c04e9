"""One process against ``--processes N``: K fake headsets on the same box, in interleaved pairs.

    python -m benchmarks.processes [--sessions 4] [--pairs 2] [--duration 40] [--processes 2] [--hololens2 K]

Each run starts ``vvcast serve`` (640x480 @ 30 fps, VP8, ``--no-adapt`` so that the resolution stays put) as its
own process on 127.0.0.1, waits for /readyz, and replays HoloLens traces 1..K at once as ``vvcast replay --json``
processes (``--no-adapt``). The two settings alternate within each pair, the pair after in the other order
(1, N, N, 1, ...), so the box's drift falls on both alike. Per run it prints each session's fps, M2P p95 and
largest gap between shown frames, and the headsets' own CPU share: their processes' CPU time (rusage, user +
system) over the run's wall time and the box's cores, i.e. how much of the box the measuring clients took from
the server; the server's share likewise (its process and its workers, from /proc over the same window); and the
share of the box left idle (/proc/stat), which says whether the cores, rather than one interpreter, were the limit.
``--hololens2 K`` makes K of the sessions HoloLens-2-class (two 1440x936 eyes @ 60 fps, H.264, adapting: the server
then adapts, and the 640x480 headsets ask ``--no-adapt`` in their hello), to see whether each holds its own rate
beside the others. The lead runs it on a quiet box for the numbers (docs/measurements.md);
``--duration 5`` checks it runs.
"""

from __future__ import annotations

import argparse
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

from benchmarks.proc_cpu import box_times, tree_cpu_s
from headset.network_faults import HOLOLENS2, free_port

REPO = Path(__file__).resolve().parents[1]
TRACES = REPO.parent / "shared" / "traces" / "hololens"
STREAM = ("--width", "640", "--height", "480", "--codec", "vp8", "--no-adapt")


@dataclass(frozen=True)
class Run:
    """One run: the processes it served with and each session's summary, with the headsets' CPU share (0..1 of the
    box)."""

    processes: int
    sessions: list[dict]
    headsets_cpu_share: float
    wall_s: float
    #: the server's processes' CPU over the window, and the box's idle time, as shares of the box (0..1)
    server_cpu_share: float | None = None
    box_idle_share: float | None = None


def _ready(url: str, proc: subprocess.Popen, within_s: float = 180.0) -> None:
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise SystemExit(f"vvcast serve ended before it was ready (exit {proc.returncode})")
        try:
            with urllib.request.urlopen(url + "/readyz", timeout=1) as r:
                if r.status == 200:
                    return
        except OSError:
            pass
        time.sleep(0.2)
    raise SystemExit(f"vvcast serve was not ready within {within_s:.0f} s")


def _wait_with_cpu(proc: subprocess.Popen) -> float:
    """Wait for ``proc``; its CPU time (user + system, s) as the kernel counted it."""
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return usage.ru_utime + usage.ru_stime


def run_once(
    processes: int | str,
    sessions: int,
    duration_s: float,
    work: Path,
    log: Path,
    audio: bool = False,
    hololens2: int = 0,
) -> Run:
    """One run of ``sessions`` fake headsets against a box of ``processes``, the last ``hololens2`` of them
    HoloLens-2-class; without ``audio`` the server sends no sound (the capacity measured is the video's, as the
    one-process numbers were first taken)."""
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    server_stream = STREAM if not hololens2 else tuple(a for a in STREAM if a != "--no-adapt")
    serve = [sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--fps", "30", *server_stream]
    serve += ["--processes", str(processes), "--max-sessions", str(max(8, sessions)), "--log-level", "warning"]
    serve += [] if audio else ["--no-audio"]
    server = subprocess.Popen(serve, stdout=log.open("ab"), stderr=subprocess.STDOUT)
    try:
        _ready(url, server)
        outs = [work / f"p{processes}-{i}-{time.monotonic_ns()}.json" for i in range(sessions)]
        t0, server_cpu0, box0 = time.monotonic(), tree_cpu_s(server.pid), box_times()
        replays = [
            subprocess.Popen(
                [sys.executable, "-m", "server.cli", "replay", str(TRACES / f"{i % 4 + 1}.csv"), "--url", url]
                + (HOLOLENS2 if i >= sessions - hololens2 else ["--fps", "30", *STREAM])
                + ["--duration", str(duration_s), "--json", str(out), "--quiet"],
                stdout=subprocess.DEVNULL,
                stderr=log.open("ab"),
            )
            for i, out in enumerate(outs)
        ]
        cpu_s = sum(_wait_with_cpu(p) for p in replays)
        wall_s = time.monotonic() - t0
        server_cpu_s, box1 = tree_cpu_s(server.pid) - server_cpu0, box_times()
        cores = os.cpu_count() or 1
        idle = (box1[0] - box0[0]) / max(1, box1[1] - box0[1])
        summaries = []
        for p, out in zip(replays, outs, strict=True):
            if p.returncode != 0 or not out.exists():
                summaries.append({"failed": f"exit {p.returncode}"})
            else:
                summaries.append(json.loads(out.read_text())["summary"])
        return Run(processes, summaries, cpu_s / (wall_s * cores), wall_s, server_cpu_s / (wall_s * cores), idle)
    finally:
        stop(server)


def stop(server: subprocess.Popen, within_s: float = 60.0) -> None:
    """SIGTERM (the server drains), then SIGKILL if it has not ended within ``within_s``."""
    server.send_signal(signal.SIGTERM)
    try:
        server.wait(within_s)
    except subprocess.TimeoutExpired:
        server.kill()
        server.wait()


def _cell(value: float | None, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def report(run: Run) -> None:
    print(
        f"--processes {run.processes}: {len(run.sessions)} sessions, of the box's {os.cpu_count()} cores: "
        f"headsets' CPU {run.headsets_cpu_share:.0%}, the server's {_cell(run.server_cpu_share, '.0%')}, "
        f"idle {_cell(run.box_idle_share, '.0%')}"
    )
    for i, s in enumerate(run.sessions):
        if "failed" in s:
            print(f"  session {i}: failed ({s['failed']})")
            continue
        p95 = (s.get("m2p_ms") or {}).get("p95")
        st = s.get("stream") or {}
        print(
            f"  session {i} ({st.get('width')}x{st.get('height')} @ {st.get('fps')}): "
            f"{_cell(s.get('fps'), '.1f')} fps, M2P p95 {_cell(p95, '.0f')} ms, "
            f"largest gap {_cell(s.get('max_gap_ms'), '.0f')} ms"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.processes", description=__doc__.split("\n\n")[0])
    ap.add_argument("--sessions", type=int, default=4, help="fake headsets at once (default 4)")
    ap.add_argument("--pairs", type=int, default=2, help="interleaved pairs of runs (default 2)")
    ap.add_argument("--duration", type=float, default=40.0, help="seconds each replay runs (default 40)")
    ap.add_argument("--processes", type=int, default=2, help="the box's processes against 1 (default 2)")
    ap.add_argument("--audio", action="store_true", help="serve the demo's sound too (default: video only)")
    ap.add_argument("--hololens2", type=int, default=0, help="of the sessions, HoloLens-2-class ones (default 0)")
    args = ap.parse_args(argv)
    if args.sessions < 1 or args.pairs < 1 or args.duration <= 0 or args.processes < 2:
        ap.error("--sessions and --pairs must be >= 1, --duration > 0, --processes >= 2")
    if not 0 <= args.hololens2 <= args.sessions:
        ap.error(f"--hololens2 must be 0..--sessions ({args.sessions}), got {args.hololens2}")
    if not TRACES.is_dir():
        print(f"python -m benchmarks.processes: error: no HoloLens traces at {TRACES}", file=sys.stderr)
        return 2
    sound = "with sound" if args.audio else "no sound"
    what = f"{args.sessions - args.hololens2} sessions 640x480 @ 30 fps VP8 --no-adapt"
    what += f" and {args.hololens2} HoloLens-2-class (2 x 1440x936 @ 60, H.264, adapting)" if args.hololens2 else ""
    what += f", {sound}, {args.duration:g} s"
    print(f"{what}, load {os.getloadavg()}")
    with tempfile.TemporaryDirectory(prefix="vvcast-processes-") as tmp:
        work = Path(tmp)
        log = work / "serve.log"
        for pair in range(args.pairs):
            order = (1, args.processes) if pair % 2 == 0 else (args.processes, 1)
            for n in order:
                report(run_once(n, args.sessions, args.duration, work, log, args.audio, args.hololens2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
