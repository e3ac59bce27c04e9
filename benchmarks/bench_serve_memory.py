"""Resident memory of ``vvcast serve`` playing an imported sequence, against the demo asset (targets: no
more than 200 MB above the demo's for a 300-frame sequence), and the frame rate the fake headset gets.

    .venv/bin/python -m benchmarks.bench_serve_memory ASSET [ASSET ...] [--seconds 20] [--trace PATH]

For the demo and each ASSET (a volumetric video directory): starts ``python -m server.cli serve --asset ASSET``
on a free 127.0.0.1 port, replays a HoloLens trace against it for ``--seconds`` with ``headset``, and
prints the server's peak resident memory (VmHWM), its resident memory at the end (VmRSS) and the replay's fps.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _status_kb(pid: int, key: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    return 0


def measure(asset: Path | None, trace: Path, seconds: float) -> dict:
    from headset import ReplayConfig, ReplaySession
    from predictor.traces.loader import load_trace
    from predictor.traces.sampling import interpolate

    port = _free_port()
    cmd = [sys.executable, "-m", "server.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]
    if asset is not None:
        cmd += ["--asset", str(asset)]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 180
        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=1).read()
                break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"server did not start: {proc.stderr.read() if proc.stderr else ''}") from None
                time.sleep(0.3)
        idle_kb = _status_kb(proc.pid, "VmRSS")
        tr = load_trace(trace)
        config = ReplayConfig(url=f"http://127.0.0.1:{port}", duration_s=seconds)
        result = asyncio.run(ReplaySession(tr, config, lambda t_s: interpolate(tr, t_s)).run())
        return {
            "idle_mb": idle_kb / 1024,
            "peak_mb": _status_kb(proc.pid, "VmHWM") / 1024,
            "end_mb": _status_kb(proc.pid, "VmRSS") / 1024,
            "fps": result.summary["fps"],
            "m2p_p50": (result.summary.get("m2p_ms") or {}).get("p50"),
        }
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("assets", nargs="*", type=Path)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--trace", type=Path, default=REPO.parent / "shared" / "traces" / "hololens" / "1.csv")
    args = ap.parse_args()
    rows = [("demo (wave.json)", measure(None, args.trace, args.seconds))]
    for a in args.assets:
        rows.append((str(a), measure(a, args.trace, args.seconds)))
    print(f"machine: {os.cpu_count()} CPUs, load average {', '.join(f'{x:.1f}' for x in os.getloadavg())}")
    print(f"{'asset':48} {'idle MB':>8} {'peak MB':>8} {'end MB':>7} {'fps':>6} {'M2P p50':>8}")
    for name, m in rows:
        m2p = "" if m["m2p_p50"] is None else f"{m['m2p_p50']:.1f}"
        print(f"{name[-48:]:48} {m['idle_mb']:8.0f} {m['peak_mb']:8.0f} {m['end_mb']:7.0f} {m['fps']:6.1f} {m2p:>8}")
    base = rows[0][1]["peak_mb"]
    for name, m in rows[1:]:
        print(f"{name[-48:]}: peak {m['peak_mb'] - base:+.0f} MB against the demo")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
