"""Headsets back after a server restart: how long from the new server answering /readyz to every headset streaming.

    python -m benchmarks.restart [--runs 5] [--clients 8] [--signal TERM]

Each run starts `vvcast serve` as its own process on a free 127.0.0.1 port and ``--clients`` fake headsets, each
`vvcast replay TRACE --reconnect --json OUT` as its own process (HoloLens traces 1, 2, ... from
../shared/traces/hololens), waits until all of them have a session and stream, stops the server with ``--signal``
(SIGTERM: it drains, asking the clients to move, as an orchestrator's stop does; SIGINT: the same from a terminal)
and starts it again on the same port. Then it waits until every headset is back (a session each, and
``--after`` seconds more: a session is counted from its WebSocket, before WebRTC and the first frame), ends the
replays with SIGINT (they write what they measured) and reads their records. All times are CLOCK_MONOTONIC (ms),
which the replays' own clock is, so the processes' times compare.

Per run a table: each headset's reconnect attempts, when its successful attempt began (the backoff's part), when
it had its new session (WebSocket, hello and WebRTC connected), and its arrival: the first frame shown of its new
session; every time relative to /readyz answering. The target (median over the runs of /readyz to the last
headset's arrival) is printed with PASS/FAIL.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

from headset.network_faults import free_port

REPO = Path(__file__).resolve().parents[1]
TRACES = REPO.parent / "shared" / "traces" / "hololens"
TARGET_S = 3.0  # /readyz to the last headset streaming, median of the runs


def _now_ms() -> float:
    return time.monotonic() * 1000.0


def _get(url: str, timeout_s: float = 0.5) -> dict | None:
    """The JSON body of a 200 answer, None for anything else (refused, 503, a timeout)."""
    try:
        with urllib.request.urlopen(url, timeout=timeout_s) as r:
            return json.loads(r.read()) if r.status == 200 else None
    except (OSError, ValueError, urllib.error.HTTPError):
        return None


def _wait(check, within_s: float, every_s: float = 0.02):
    """Poll ``check()`` until it returns something truthy (returned) or ``within_s`` passes (None)."""
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        got = check()
        if got:
            return got
        time.sleep(every_s)
    return None


@dataclass
class Arrival:
    """One headset's way back (ms relative to /readyz answering; None: it did not get there)."""

    trace: str
    attempts: int | None = None
    tried_ms: float | None = None  # its successful attempt began
    session_ms: float | None = None  # the new session up (WebRTC connected)
    shown_ms: float | None = None  # the first frame of the new session shown
    sessions: int = 0


@dataclass
class Run:
    stopped_ms: float  # the stop signal sent (ms relative to /readyz)
    down_ms: float  # the old server's process ended
    started_ms: float  # the new one launched
    arrivals: list[Arrival] = field(default_factory=list)

    @property
    def last_s(self) -> float:
        shown = [a.shown_ms for a in self.arrivals]
        return float("inf") if any(s is None for s in shown) or not shown else max(shown) / 1000.0


class Server:
    def __init__(self, port: int, log: Path, options: list[str]) -> None:
        cmd = [sys.executable, "-m", "server.cli", "serve", "--port", str(port), *options]
        self.url = f"http://127.0.0.1:{port}"
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=log.open("ab"), stderr=subprocess.STDOUT)

    def ready_ms(self, within_s: float = 90.0) -> float:
        """When /readyz first answered 200 (CLOCK_MONOTONIC ms); SystemExit when it does not."""
        if _wait(lambda: self.proc.poll() is not None or _get(self.url + "/readyz", 0.2) is not None, within_s):
            if self.proc.poll() is None:
                return _now_ms()
        raise SystemExit(f"the server on {self.url} did not answer /readyz within {within_s:.0f} s")

    def sessions(self) -> int:
        body = _get(self.url + "/healthz")
        return -1 if body is None else int(body["sessions"])

    def stop(self, sig: signal.Signals, within_s: float = 30.0) -> None:
        self.proc.send_signal(sig)
        try:
            self.proc.wait(within_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def _replay(url: str, trace: Path, out: Path, args: argparse.Namespace) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "server.cli", "replay", str(trace), "--url", url, "--reconnect", "--quiet"]
    cmd += ["--json", str(out), "--width", str(args.width), "--height", str(args.height), "--warmup", "0"]
    if args.late_drop_ms is not None:
        cmd += ["--late-drop-ms", str(args.late_drop_ms)]
    return subprocess.Popen(cmd, cwd=REPO, stdout=out.with_suffix(".log").open("wb"), stderr=subprocess.STDOUT)


def _all_streaming(server: Server, replays: list[subprocess.Popen], outs: list[Path], clients: int) -> bool:
    """True once the server holds ``clients`` sessions; SystemExit when a replay ended before (its last lines)."""
    for proc, out in zip(replays, outs, strict=True):
        if proc.poll() is not None:
            tail = out.with_suffix(".log").read_text(errors="replace")[-600:]
            raise SystemExit(f"a replay ended (exit {proc.returncode}) before the restart: {tail}")
    return server.sessions() >= clients


def _arrival(trace: str, out: Path, stopped_ms: float, ready_ms: float) -> Arrival:
    """One headset's way back through the restart: its first reconnect that ended after the stop signal (a session
    lost just before it comes back through the restart too; a later loss, e.g. a connection that failed under
    load, is another story: ``sessions`` shows it) and the first frame shown after."""
    got = Arrival(trace)
    if not out.is_file():
        return got
    data = json.loads(out.read_text())
    s = data["summary"]
    got.sessions = len(s["sessions"])
    losses = [e for e in s["reconnects"] if e["back_ms"] is None or e["back_ms"] >= stopped_ms]
    if not losses:
        return got
    back = losses[0]
    got.attempts = back["attempts"]
    if back.get("tried_ms") is not None:
        got.tried_ms = back["tried_ms"] - ready_ms
    if back["back_ms"] is not None:
        got.session_ms = back["back_ms"] - ready_ms
        shown = [f["shown_ms"] for f in data["frames"] if f["shown_ms"] >= back["back_ms"]]
        if shown:
            got.shown_ms = min(shown) - ready_ms
    return got


def run_once(args: argparse.Namespace, work: Path, n: int) -> Run:
    port = free_port()
    options = ["--fps", str(args.fps), "--max-sessions", str(max(8, args.clients)), "--log-level", "warning"]
    options += [] if args.audio else ["--no-audio"]
    log = work / f"serve-{n}.log"
    traces = [TRACES / f"{1 + i % 10}.csv" for i in range(args.clients)]
    outs = [work / f"run{n}-headset{i}.json" for i in range(args.clients)]
    replays: list[subprocess.Popen] = []
    server = Server(port, log, options)
    try:
        server.ready_ms()
        replays = [_replay(server.url, t, o, args) for t, o in zip(traces, outs, strict=True)]
        if not _wait(lambda: _all_streaming(server, replays, outs, args.clients), 120.0, 0.2):
            raise SystemExit(f"the {args.clients} headsets did not all get a session (log: {log})")
        time.sleep(args.settle)
        stopped = _now_ms()
        server.stop(signal.Signals[f"SIG{args.signal}"])
        down = _now_ms()
        server = Server(port, log, options)
        started = _now_ms()
        ready = server.ready_ms()
        _wait(lambda: server.sessions() >= args.clients, 60.0, 0.2)
        time.sleep(args.after)
    finally:  # Ctrl-C and every error too: nothing is left running
        for proc in replays:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in replays:
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                proc.kill()
        server.stop(signal.SIGTERM)
    run = Run(stopped - ready, down - ready, started - ready)
    run.arrivals = [_arrival(t.stem, o, stopped, ready) for t, o in zip(traces, outs, strict=True)]
    return run


def _ms(v: float | None) -> str:
    return "-" if v is None else f"{v:+.0f}"


def print_run(n: int, run: Run) -> None:
    print(
        f"run {n}: stop signal at {_ms(run.stopped_ms)} ms, old server gone at {_ms(run.down_ms)} ms, new one "
        f"launched at {_ms(run.started_ms)} ms, /readyz answered at 0 ms (down -> up {-run.stopped_ms / 1000:.2f} s)"
    )
    print("| headset (trace) | attempts | successful attempt ms | session up ms | first frame ms | sessions |")
    print("| --- | --- | --- | --- | --- | --- |")
    for a in sorted(run.arrivals, key=lambda a: float("inf") if a.shown_ms is None else a.shown_ms):
        cells = [a.trace, str(a.attempts or "-"), _ms(a.tried_ms), _ms(a.session_ms), _ms(a.shown_ms), str(a.sessions)]
        print("| " + " | ".join(cells) + " |")
    print(f"/readyz to the last headset streaming: {run.last_s:.2f} s\n", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.restart", description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=5, help="restarts, each with a fresh server (default 5)")
    parser.add_argument("--clients", type=int, default=8, help="fake headsets (default 8)")
    parser.add_argument("--signal", choices=("TERM", "INT"), default="TERM", help="how the server is stopped")
    parser.add_argument("--fps", type=int, default=10, help="the server's frame rate (default 10)")
    parser.add_argument("--width", type=int, default=320, help="each headset's frame width px (default 320)")
    parser.add_argument("--height", type=int, default=240, help="each headset's frame height px (default 240)")
    parser.add_argument("--settle", type=float, default=3.0, help="seconds of streaming before the stop (default 3)")
    parser.add_argument(
        "--after", type=float, default=8.0, help="seconds after every headset has a session again (default 8)"
    )
    parser.add_argument(
        "--late-drop-ms",
        type=float,
        metavar="MS",
        help="the replays' --late-drop-ms (default theirs; 0: every frame that comes counts as shown)",
    )
    parser.add_argument(
        "--audio",
        action="store_true",
        help="serve the demo's sound too (default: none; what is measured is the reconnect, and eight sessions "
        "with sound each, their fake headsets on the same 2 cores, are more than the box shows on time)",
    )
    parser.add_argument("--keep", metavar="DIR", help="keep the servers' and replays' logs and records in DIR")
    args = parser.parse_args(argv)
    if not TRACES.is_dir():
        print(f"benchmarks.restart: error: no HoloLens traces in {TRACES}", file=sys.stderr)
        return 2
    runs: list[Run] = []
    where = contextlib.nullcontext(args.keep) if args.keep else tempfile.TemporaryDirectory(prefix="vvcast-restart-")
    with where as tmp:
        Path(tmp).mkdir(parents=True, exist_ok=True)
        for n in range(1, args.runs + 1):
            try:
                runs.append(run_once(args, Path(tmp), n))
            except SystemExit as exc:  # this run could not be measured: said, and counted as never back
                print(f"run {n}: not measured: {exc}\n", flush=True)
                runs.append(Run(float("nan"), float("nan"), float("nan")))
                continue
            print_run(n, runs[-1])
    lasts = [r.last_s for r in runs]
    median = statistics.median(lasts)
    ok = median <= TARGET_S
    per_run = ", ".join(f"{v:.2f}" for v in lasts)
    print(f"/readyz to the last of {args.clients} headsets streaming, per run (s): {per_run}")
    print(f"median of {len(runs)}: {median:.2f} s; target <= {TARGET_S:.1f} s: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
