"""The server under load and over time (its long targets); prints a table with PASS/FAIL.

    python -m benchmarks.stress load [--duration 20]       # a client at the maximum allowed rate and size
    python -m benchmarks.stress soak [--minutes 20]         # 4 sessions at 640x480 @ 30 for 20 minutes

Each runs `vvcast serve` as its own process on 127.0.0.1 and the fake headsets (`vvcast replay --json`) as their
own processes, so that the measuring clients do not share an event loop with the server.

- load: a replay of HoloLens trace 1 alone (its M2P p95 idle), then again while another client sends as much as
  the server admits (``--max-messages-per-s`` messages a second, filling ``--max-bytes-per-s``, of well-formed
  poses padded to size). Target: the replay's M2P p95 within 10% of its idle value.
- soak: 4 replays at once, one after another until ``--minutes`` are up (each replay is one trace's length, so the
  sessions come and go as headsets do). Every 10 s the server's resident memory, threads and open file descriptors
  are sampled, and its render workers (GL contexts) from /metrics. Targets: resident memory growth <= 30 MB after
  the first 2 minutes, as the last 5 minutes against minutes 2-7, both by the median and by the peak (four
  sessions' frames in flight come and go by tens of MB, so one sample against another says little; the peak
  after 2 minutes against the sample at 2 minutes is printed too, unjudged); threads, descriptors and render
  workers back to their idle values once the sessions have ended; M2P p95 of the last 5 minutes within 20% of the
  first 5.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
TRACES = REPO.parent / "shared" / "traces" / "hololens"

ATTACKER = r"""
import asyncio, json, sys, time, aiohttp
url, rate, size, duration = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
async def main():
    async with aiohttp.ClientSession() as http:
        ws = await http.ws_connect(url + "/ws")
        await ws.send_str(json.dumps({"type": "hello", "version": 1, "client": "load", "width": 160, "height": 120}))
        seq, t0 = 0, time.monotonic()
        sent = 0
        while time.monotonic() - t0 < duration:
            seq += 1
            msg = {"type": "pose", "seq": seq, "t_ms": time.monotonic() * 1000.0, "position": [0, 1.6, 0],
                   "orientation": [0, 0, 0, 1], "pad": ""}
            msg["pad"] = "x" * max(0, size - len(json.dumps(msg)))
            await ws.send_str(json.dumps(msg))
            sent += 1
            await asyncio.sleep(max(0.0, t0 + sent / rate - time.monotonic()))
            while True:  # drain what the server says (errors, pings), without blocking
                try:
                    m = await ws.receive(timeout=0.0001)
                except asyncio.TimeoutError:
                    break
                if m.type != aiohttp.WSMsgType.TEXT:
                    print("closed", m.type, flush=True); return
                d = json.loads(m.data)
                if d.get("type") == "ping":
                    await ws.send_str(json.dumps({"type": "pong", "id": d["id"], "client_ms": time.monotonic() * 1e3}))
        print("sent", sent, flush=True)
asyncio.run(main())
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    def __init__(self, log: Path, *extra: str) -> None:
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        cmd = [sys.executable, "-m", "server.cli", "serve", "--port", str(self.port), *extra]
        self._log = log.open("ab")
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=self._log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            try:
                with urllib.request.urlopen(self.url + "/healthz", timeout=2) as r:
                    if r.status == 200:
                        return
            except OSError:
                time.sleep(0.2)
        raise SystemExit(f"the server did not come up (log: {log})")

    def sample(self) -> dict[str, float]:
        status = Path(f"/proc/{self.proc.pid}/status").read_text()
        fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
        with urllib.request.urlopen(self.url + "/metrics", timeout=5) as r:
            metrics = r.read().decode()
        workers = next(
            (float(line.split()[-1]) for line in metrics.splitlines() if line.startswith("vvcast_render_workers ")),
            float("nan"),
        )
        return {
            "rss_mb": int(fields["VmRSS"].split()[0]) / 1024.0,
            # every thread (CPython does not name its threads for the OS: /proc shows them all as "python", so the
            # event loop's bounded default executor cannot be told apart here; soak() judges the trend instead)
            "threads": int(fields["Threads"].strip()),
            "fds": len(os.listdir(f"/proc/{self.proc.pid}/fd")),
            "render_workers": workers,
        }

    def close(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self._log.close()


def _replay(url: str, trace: Path, out: Path, duration_s: float | None, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "server.cli", "replay", str(trace), "--url", url, "--json", str(out), "--quiet"]
    if duration_s is not None:
        cmd += ["--duration", str(duration_s)]
    return subprocess.Popen([*cmd, *extra], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)


def _summary(path: Path) -> dict:
    return json.loads(path.read_text())


def _row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def load(args: argparse.Namespace, work: Path) -> bool:
    server = Server(work / "serve.log")
    try:
        from server.config import ServerConfig

        limits = ServerConfig()
        size = limits.max_bytes_per_s // limits.max_messages_per_s  # both budgets full at once
        runs = {}
        for label in ("idle", "under load"):
            attacker = None
            if label == "under load":
                attacker = subprocess.Popen(
                    [
                        sys.executable,
                        "-c",
                        ATTACKER,
                        server.url,
                        str(limits.max_messages_per_s),
                        str(size),
                        str(args.duration + 10),
                    ],
                    stdout=subprocess.PIPE,
                    text=True,
                )
                time.sleep(2.0)
            out = work / f"replay-{label.replace(' ', '-')}.json"
            _replay(server.url, TRACES / "1.csv", out, args.duration).wait()
            if attacker is not None:
                attacker.terminate()
                attacker.wait(10)
            runs[label] = _summary(out)["summary"]
    finally:
        server.close()
    idle, loaded = runs["idle"]["m2p_ms"]["p95"], runs["under load"]["m2p_ms"]["p95"]
    ok = loaded <= 1.10 * idle
    print(f"load: a client at {limits.max_messages_per_s} messages/s of {size} bytes ({limits.max_bytes_per_s} B/s)")
    print(_row(["run", "fps", "M2P p50 ms", "M2P p95 ms"]))
    print(_row(["---"] * 4))
    for label, s in runs.items():
        print(_row([label, f"{s['fps']:.1f}", f"{s['m2p_ms']['p50']:.1f}", f"{s['m2p_ms']['p95']:.1f}"]))
    print(f"target: p95 under load <= 1.10 x idle ({1.10 * idle:.1f} ms): {loaded:.1f} ms {'PASS' if ok else 'FAIL'}")
    return ok


def soak(args: argparse.Namespace, work: Path) -> bool:
    server = Server(work / "serve.log")
    samples: list[tuple[float, dict[str, float]]] = []
    frames: list[tuple[float, float]] = []  # (seconds since start, M2P ms)
    try:
        time.sleep(2.0)
        idle = server.sample()
        t0 = time.monotonic()
        end = t0 + args.minutes * 60.0
        traces = sorted(TRACES.glob("*.csv"), key=lambda p: int(p.stem))
        running: list[tuple[subprocess.Popen, Path, float]] = []
        n = 0
        next_sample = t0
        while time.monotonic() < end or running:
            while time.monotonic() < end and len(running) < 4:
                out = work / f"soak-{n}.json"
                left = end - time.monotonic()
                running.append(
                    (_replay(server.url, traces[n % len(traces)], out, min(120.0, left)), out, time.monotonic())
                )
                n += 1
            for item in list(running):
                proc, out, started = item
                if proc.poll() is not None:
                    running.remove(item)
                    if out.is_file():
                        data = _summary(out)
                        clock = data["summary"]["clock"]
                        for f in data["frames"]:
                            if f["m2p_ms"] is not None and not f["warmup"]:
                                frames.append(
                                    (started - t0 + (f["shown_ms"] - clock["client_start_ms"]) / 1000.0, f["m2p_ms"])
                                )
            if time.monotonic() >= next_sample:
                samples.append((time.monotonic() - t0, server.sample()))
                next_sample += 10.0
            time.sleep(0.5)
        time.sleep(8.0)  # the last sessions' resources are released (each within 5 s)
        after = server.sample()
    finally:
        server.close()
    warm = [s for t, s in samples if t >= 120.0] or [s for _, s in samples]
    growth = max(s["rss_mb"] for s in warm) - warm[0]["rss_mb"]
    # a leak grows with the sessions served; four sessions' own buffers come and go: the median resident memory of
    # the last 5 minutes against that of the 5 minutes after the warm-up
    early = [s["rss_mb"] for t, s in samples if 120.0 <= t < 420.0] or [warm[0]["rss_mb"]]
    late = [s["rss_mb"] for t, s in samples if t >= args.minutes * 60.0 - 300.0] or [warm[-1]["rss_mb"]]
    trend = float(np.median(late) - np.median(early))
    peak_growth = max(late) - max(early)  # the busiest moment late against the busiest moment early
    # threads: pools that fill up once (the loop's default executor: at most cores + 4) stop growing; a leak does not
    first_threads = max([s["threads"] for t, s in samples if t < 300.0] or [idle["threads"]])
    first = [m for t, m in frames if t < 300.0]
    last = [m for t, m in frames if t >= args.minutes * 60.0 - 300.0]
    p95_first = float(np.percentile(first, 95)) if first else float("nan")
    p95_last = float(np.percentile(last, 95)) if last else float("nan")
    checks = [
        ("resident memory: peak after 2 min - at 2 min (MB)", f"{growth:.1f}", None),
        ("resident memory growth: median last 5 min - median min 2-7 (MB)", f"{trend:.1f}", trend <= 30.0),
        ("resident memory growth: peak last 5 min - peak min 2-7 (MB)", f"{peak_growth:.1f}", peak_growth <= 30.0),
        (
            "threads idle / most in the first 5 min -> after",
            f"{idle['threads']} / {first_threads} -> {after['threads']}",
            after["threads"] <= first_threads,
        ),
        ("open fds idle -> after", f"{idle['fds']} -> {after['fds']}", after["fds"] <= idle["fds"]),
        ("render workers (GL contexts) after", f"{after['render_workers']:.0f}", after["render_workers"] == 0),
        ("M2P p95 first 5 min -> last 5 min (ms)", f"{p95_first:.1f} -> {p95_last:.1f}", p95_last <= 1.2 * p95_first),
    ]
    print(f"soak: {args.minutes} min, 4 sessions at a time, {n} replays, {len(frames)} frames measured")
    print(_row(["check", "value", "verdict"]))
    print(_row(["---"] * 3))
    for name, value, ok in checks:
        print(_row([name, value, "" if ok is None else "PASS" if ok else "FAIL"]))
    print(
        _row(
            [
                "rss MB min / max",
                f"{min(s['rss_mb'] for _, s in samples):.0f} / {max(s['rss_mb'] for _, s in samples):.0f}",
                "",
            ]
        )
    )
    return all(ok for _, _, ok in checks if ok is not None)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.stress", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="what", required=True)
    lp = sub.add_parser("load")
    lp.add_argument("--duration", type=float, default=20.0, help="seconds of each replay (default 20)")
    sp = sub.add_parser("soak")
    sp.add_argument("--minutes", type=float, default=20.0, help="how long (default 20)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="vvcast-stress-") as tmp:
        ok = (load if args.what == "load" else soak)(args, Path(tmp))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
