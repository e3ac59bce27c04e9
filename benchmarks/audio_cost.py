"""What the sound costs the server per session: one fake headset against ``vvcast serve`` with its sound and with
``--no-audio``, in interleaved pairs.

    python -m benchmarks.audio_cost [--pairs 5] [--window 30] [--trace 1]

Each run starts ``vvcast serve --processes 1`` (640x480 @ 30 fps, VP8, the demo and its soundtrack) on 127.0.0.1,
replays one HoloLens trace with ``vvcast replay`` for the window plus 10 s, and reads the server process's CPU time
(user + system, all its threads, from /proc) over ``--window`` seconds from 8 s in, when the session and its sound
are running. The two settings alternate within each pair, the pair after in the other order (sound, none, none,
sound, ...), so the box's drift falls on both alike. It prints each run's server and headset CPU (% of one core),
fps and M2P p95, each pair's difference, and the median difference: what one session's sound adds. The lead
runs it on a quiet box for the numbers (docs/measurements.md); ``--pairs 1 --window 5`` checks it runs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from benchmarks.processes import STREAM, TRACES, _ready, stop
from headset.network_faults import free_port

WARMUP_S = 8.0  # from the replay's start to the window's: connected, the sound past its settling (2 s at most)
TICKS_S = os.sysconf("SC_CLK_TCK")


@dataclass(frozen=True)
class Run:
    """One run: with ``audio`` or not, the server's and the headset's CPU over the window (% of one core), and
    the replay's summary."""

    audio: bool
    server_pct: float
    headset_pct: float
    summary: dict


def _cpu_s(pid: int) -> float:
    """A process's CPU time so far (user + system, s), from /proc/PID/stat (fields 14 and 15)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS_S


def run_once(audio: bool, window_s: float, trace: Path, work: Path, log: Path) -> Run:
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    serve = [sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--fps", "30", *STREAM]
    serve += ["--processes", "1", "--log-level", "warning"] + ([] if audio else ["--no-audio"])
    server = subprocess.Popen(serve, stdout=log.open("ab"), stderr=subprocess.STDOUT)
    try:
        _ready(url, server)
        out = work / f"{'audio' if audio else 'none'}-{time.monotonic_ns()}.json"
        replay = subprocess.Popen(
            [sys.executable, "-m", "server.cli", "replay", str(trace), "--url", url, "--fps", "30", *STREAM]
            + ["--duration", str(window_s + WARMUP_S + 2.0), "--json", str(out), "--quiet"],
            stdout=subprocess.DEVNULL,
            stderr=log.open("ab"),
        )
        time.sleep(WARMUP_S)
        s0, h0, t0 = _cpu_s(server.pid), _cpu_s(replay.pid), time.monotonic()
        time.sleep(window_s)
        s1, h1, t1 = _cpu_s(server.pid), _cpu_s(replay.pid), time.monotonic()
        if replay.wait(window_s + 120.0) != 0 or not out.exists():
            raise SystemExit(f"vvcast replay failed (exit {replay.returncode}); see {log}")
        summary = json.loads(out.read_text())["summary"]
        wall = t1 - t0
        return Run(audio, 100.0 * (s1 - s0) / wall, 100.0 * (h1 - h0) / wall, summary)
    finally:
        stop(server)


def report(run: Run) -> None:
    s = run.summary
    sound = s.get("audio") or {}
    print(
        f"  {'sound' if run.audio else 'none '}: server {run.server_pct:5.1f} % of a core, headset "
        f"{run.headset_pct:5.1f} %, {s.get('fps', 0):.1f} fps, M2P p95 {(s.get('m2p_ms') or {}).get('p95', 0):.0f} ms"
        + (
            f", markers {sound['matched']} of {sound['markers']}, |offset| p95 {sound['abs_offset_ms_p95']} ms"
            if sound
            else ""
        )
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="benchmarks.audio_cost", description=__doc__.split("\n\n")[0])
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--window", type=float, default=30.0, help="seconds of CPU counted per run")
    parser.add_argument("--trace", type=int, default=1, help="HoloLens trace number (../shared/traces/hololens)")
    args = parser.parse_args(argv)
    trace = TRACES / f"{args.trace}.csv"
    if not trace.exists():
        raise SystemExit(f"benchmarks.audio_cost: no trace {trace}")
    diffs, headset_diffs = [], []
    with tempfile.TemporaryDirectory(prefix="vvcast-audio-cost-") as tmp:
        work = Path(tmp)
        log = work / "serve.log"
        for pair in range(args.pairs):
            order = (True, False) if pair % 2 == 0 else (False, True)
            print(f"pair {pair + 1}:")
            runs = {}
            for audio in order:
                runs[audio] = run_once(audio, args.window, trace, work, log)
                report(runs[audio])
            diffs.append(runs[True].server_pct - runs[False].server_pct)
            headset_diffs.append(runs[True].headset_pct - runs[False].headset_pct)
            added = f"{diffs[-1]:+.1f} % of a core to the server, {headset_diffs[-1]:+.1f} % to the headset"
            print(f"  the sound adds {added}")
    print()
    print("| pairs | server: sound adds (median, % of a core) | range | headset: sound adds (median) |")
    print("|---|---|---|---|")
    print(
        f"| {len(diffs)} | {statistics.median(diffs):+.1f} | {min(diffs):+.1f} .. {max(diffs):+.1f} | "
        f"{statistics.median(headset_diffs):+.1f} |"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
