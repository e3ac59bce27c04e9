"""Networks that are not loopback-perfect (issue 15): `vvcast serve` + `vvcast replay` in a loopback-only network
namespace of their own, one condition at a time, and the issue's targets with PASS/FAIL.

    python -m benchmarks.network [--duration 60] [--warmup 5] [--only loss2,blackout] [--out DIR]

As root. The script re-runs itself under ``unshare -n`` (a new network namespace with only ``lo``, brought up), so
every rule it adds (``tc`` on ``lo``, ``iptables`` on the namespace's INPUT chain) is gone with the namespace; no
other address is touched. This kernel has no ``netem`` (../shared/recipes/README.md), so:

- loss: ``iptables -A INPUT -i lo -m statistic --mode random --probability P -j DROP`` (on ``lo`` every packet
  crosses INPUT once: P in each direction);
- bandwidth cap: ``tc qdisc add dev lo root tbf rate R burst 32kbit latency 50ms``;
- blackout: ``iptables -I INPUT -i lo -j DROP`` for the blackout's length, then ``-D``;
- delay and jitter: every packet through ``NFQUEUE`` and a small holder (``netfilterqueue``), each held for
  ``delay +- jitter`` (uniform) before it is accepted, in both directions (video, RTCP and the WebSocket alike).

Each condition is one replay of ``--duration`` seconds of a HoloLens trace, ``--warmup`` s left out, against a
fresh server; replay JSONs go to ``--out``. Conditions: the Quest-3-class and HoloLens-2-class stereo requests,
today's 640x480 @ 30 VP8, and at 640x480 @ 30: 2 % loss each way, a 3 Mbit/s cap (at the HoloLens-2-class request,
whose bitrate would otherwise climb past it), 80 ms round trip +- 10 ms jitter (kalman and baseline), a 3 s
blackout 20 s in.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from headset.records import percentile

ROOT = Path(__file__).resolve().parent.parent
TRACE = ROOT.parent / "shared" / "traces" / "hololens" / "2.csv"
VGA = ["--width", "640", "--height", "480", "--codec", "vp8"]
HOLOLENS2 = ["--views", "2", "--eye-size", "1440x936", "--fps", "60", "--codec", "h264"]
QUEST3 = ["--views", "2", "--eye-size", "2064x2208", "--fps", "72", "--codec", "h264"]
BLACKOUT_AT_S = 20.0
BLACKOUT_S = 3.0


@dataclass
class Condition:
    name: str
    what: str
    replay: list[str]
    setup: list[list[str]] = field(default_factory=list)  # commands before the replay
    delay_ms: float | None = None  # NFQUEUE one-way delay (each direction)
    jitter_ms: float = 0.0
    blackout: bool = False
    predictor: str | None = None


CONDITIONS = [
    Condition("quest3", "2x 2064x2208 @ 72, H.264", QUEST3),
    Condition("hololens2", "2x 1440x936 @ 60, H.264", HOLOLENS2),
    Condition("vga", "640x480 @ 30, VP8", VGA),
    Condition(
        "loss2",
        "640x480 @ 30, 2% loss each way",
        VGA,
        [
            [
                "iptables",
                "-A",
                "INPUT",
                "-i",
                "lo",
                "-m",
                "statistic",
                "--mode",
                "random",
                "--probability",
                "0.02",
                "-j",
                "DROP",
            ]
        ],
    ),
    Condition(
        "cap3",
        "2x 1440x936 @ 60, 3 Mbit/s cap",
        HOLOLENS2,
        [["tc", "qdisc", "add", "dev", "lo", "root", "tbf", "rate", "3mbit", "burst", "32kbit", "latency", "50ms"]],
    ),
    Condition("rtt80", "640x480 @ 30, RTT 80 +- 10 ms, kalman", VGA, delay_ms=40.0, jitter_ms=5.0, predictor="kalman"),
    Condition(
        "rtt80_baseline",
        "640x480 @ 30, RTT 80 +- 10 ms, baseline",
        VGA,
        delay_ms=40.0,
        jitter_ms=5.0,
        predictor="baseline",
    ),
    Condition("blackout", f"640x480 @ 30, {BLACKOUT_S:g} s blackout", VGA, blackout=True),
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run(cmd: list[str]) -> None:
    subprocess.run(cmd, check=True, capture_output=True)


def _clear() -> None:
    for cmd in (["iptables", "-F", "INPUT"], ["tc", "qdisc", "del", "dev", "lo", "root"]):
        subprocess.run(cmd, capture_output=True)


class _Delayer:
    """Hold each queued packet for delay +- jitter ms (uniform), then accept it, in order of release. One per
    process (queue 1 is bound once and never unbound: unbinding while ``run`` blocks hangs; the namespace goes with
    the process); :meth:`set` changes the delay for the next condition."""

    _instance: _Delayer | None = None

    @classmethod
    def get(cls, delay_ms: float, jitter_ms: float) -> _Delayer:
        if cls._instance is None:
            cls._instance = cls(delay_ms, jitter_ms)
        cls._instance.set(delay_ms, jitter_ms)
        return cls._instance

    def set(self, delay_ms: float, jitter_ms: float) -> None:
        self.delay_s = delay_ms / 1000.0
        self.jitter_s = jitter_ms / 1000.0

    def __init__(self, delay_ms: float, jitter_ms: float) -> None:
        from netfilterqueue import NetfilterQueue

        self.set(delay_ms, jitter_ms)
        self.nfq = NetfilterQueue()
        self.nfq.bind(1, self._packet)
        self._heap: list[tuple[float, int, Any]] = []
        self._lock = threading.Condition()
        self._n = 0
        self._stop = False
        threading.Thread(target=self._release, daemon=True).start()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        with contextlib.suppress(Exception):
            self.nfq.run()

    def _packet(self, pkt: Any) -> None:
        import heapq

        due = time.monotonic() + self.delay_s + random.uniform(-self.jitter_s, self.jitter_s)
        with self._lock:
            self._n += 1
            heapq.heappush(self._heap, (due, self._n, pkt))
            self._lock.notify()

    def _release(self) -> None:
        import heapq

        while not self._stop:
            with self._lock:
                while not self._heap and not self._stop:
                    self._lock.wait(0.1)
                if self._stop:
                    return
                due, _, pkt = self._heap[0]
                wait = due - time.monotonic()
                if wait > 0:
                    self._lock.wait(wait)
                    continue
                heapq.heappop(self._heap)
            pkt.accept()


def run_condition(c: Condition, args: argparse.Namespace, out_dir: Path) -> dict[str, Any]:
    port = _free_port()
    py = sys.executable
    serve = subprocess.Popen(
        # the server's defaults (heartbeat 3 s, idle timeout 5 s): a 3 s blackout must not end the session
        ["nice", py, "-m", "server.cli", "serve", "--port", str(port)],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=open(out_dir / f"{c.name}.serve.log", "w"),  # noqa: SIM115
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 0.5):
                break
            time.sleep(0.3)
        for cmd in c.setup:
            _run(cmd)
        if c.delay_ms is not None:
            _Delayer.get(c.delay_ms, c.jitter_ms)
            _run(["iptables", "-A", "INPUT", "-i", "lo", "-j", "NFQUEUE", "--queue-num", "1"])
        out = out_dir / f"{c.name}.json"
        cmd = [
            py,
            "-m",
            "server.cli",
            "replay",
            str(args.trace),
            "--url",
            f"http://127.0.0.1:{port}",
            "--duration",
            str(args.duration + args.warmup),
            "--warmup",
            str(args.warmup),
            "--json",
            str(out),
            "--quiet",
            "--poses-over",
            args.poses_over,
            *c.replay,
        ]
        if c.predictor:
            cmd += ["--predictor", c.predictor]
        t0 = time.monotonic() * 1000.0
        replay = subprocess.Popen(["nice", *cmd], cwd=ROOT, stderr=subprocess.PIPE, text=True)
        blackout_ms = None
        if c.blackout:
            time.sleep(BLACKOUT_AT_S)
            start = time.monotonic() * 1000.0
            _run(["iptables", "-I", "INPUT", "-i", "lo", "-j", "DROP"])
            time.sleep(BLACKOUT_S)
            _run(["iptables", "-D", "INPUT", "-i", "lo", "-j", "DROP"])
            blackout_ms = (start, time.monotonic() * 1000.0)
        try:
            _, err = replay.communicate(timeout=args.duration + args.warmup + 90)
        except subprocess.TimeoutExpired:
            replay.kill()
            _, err = replay.communicate()
        if not out.exists():
            return {"name": c.name, "what": c.what, "error": (err or "no output")[-300:]}
        data = json.loads(out.read_text())
        return measure(c, data, blackout_ms, t0)
    finally:
        _clear()  # the NFQUEUE rule first: packets then flow straight again (what is still held is accepted)
        serve.terminate()
        with contextlib.suppress(subprocess.TimeoutExpired):
            serve.wait(10)
        if serve.poll() is None:
            serve.kill()


def measure(c: Condition, data: dict[str, Any], blackout_ms: tuple[float, float] | None, t0: float) -> dict[str, Any]:
    s = data["summary"]
    # the summary's window: after the warm-up, up to the last pose (frames shown after the trace's end are drawn
    # from its last pose, older with every frame, and are not the network's doing)
    lo, hi = s["window_ms"]
    frames = [f for f in data["frames"] if not f["warmup"] and lo <= f["shown_ms"] <= hi]
    m2p = [f["m2p_ms"] for f in frames if f.get("m2p_ms") is not None]
    # how old the pose was when its frame reached the encoder (client clock): the uplink's share of M2P
    pose_age = [
        f["encoder_in_ms"] - f["pose_t_ms"]
        for f in frames
        if f.get("encoder_in_ms") is not None and f.get("pose_t_ms") is not None
    ]
    stream = s.get("stream") or {}
    expected = (stream.get("fps") or s.get("server_fps") or 30) * s["window_s"]
    out: dict[str, Any] = {
        "name": c.name,
        "what": c.what,
        "fps": s["fps"],
        "shown_fraction": s["frames"] / expected if expected else None,
        "m2p_p50": s["m2p_ms"]["p50"],
        "m2p_p95": s["m2p_ms"]["p95"],
        "max_gap_ms": s.get("max_gap_ms"),
        "late_200": sum(1 for v in m2p if v > 200) / max(len(m2p), 1),
        "late_500_n": sum(1 for v in m2p if v > 500),
        "pose_to_encoder_p99": percentile(pose_age, 99),
        "pose_to_encoder_max": max(pose_age, default=None),
        "poses_via": s.get("poses_via"),
        "dropped_late": s.get("frames_dropped_late"),
        "stream": f"{stream.get('width')}x{stream.get('height')}@{stream.get('fps')} {stream.get('bitrate_kbps')}k",
        "scale": stream.get("scale"),
        "reg_angle_mean": s["registration_error"]["angle_deg"]["mean"],
        "lookahead_p50": _median([f["lookahead_ms"] for f in frames if f.get("lookahead_ms") is not None]),
        "aborted": s.get("aborted"),
        "sessions": len(s.get("sessions") or []),
    }
    stats = data.get("stats") or []
    rates = [(st["server_ms"], (st.get("quality") or {}).get("bitrate_kbps"), st.get("bitrate_kbps")) for st in stats]
    out["bitrate_series"] = rates
    if blackout_ms is not None:
        back = blackout_ms[1]
        after = sorted(f["shown_ms"] for f in data["frames"] if f["shown_ms"] > back)
        out["resume_ms"] = (after[0] - back) if after else None
        out["late_500_after_blackout"] = sum(
            1 for f in data["frames"] if back < f["shown_ms"] <= hi and (f.get("m2p_ms") or 0) > 500
        )
    return out


def _median(values: list[float]) -> float | None:
    values = sorted(values)
    return values[len(values) // 2] if values else None


def _settle_s(result: dict[str, Any], cap_kbps: float) -> float | None:
    """Seconds from the first stats until the sent bitrate stays under the cap."""
    series = [(t, sent) for t, _, sent in result.get("bitrate_series", []) if sent is not None]
    if not series:
        return None
    t_first = series[0][0]
    last_over = None
    for t, sent in series:
        if sent > cap_kbps:
            last_over = t
    return 0.0 if last_over is None else (last_over - t_first) / 1000.0 + 1.0


def verdicts(results: dict[str, dict[str, Any]]) -> list[tuple[str, str, bool | None]]:
    out: list[tuple[str, str, bool | None]] = []

    def add(what: str, text: str, ok: bool | None) -> None:
        out.append((what, text, ok))

    def get(name: str) -> dict[str, Any] | None:
        r = results.get(name)
        return None if r is None or "error" in r else r

    if (r := get("quest3")) is not None:
        add("quest3 fps >= 68", f"{r['fps']:.1f} at {r['stream']}", r["fps"] >= 68)
        add("quest3 M2P p95 <= 60", f"{r['m2p_p95']:.1f}", r["m2p_p95"] <= 60)
        add("quest3 max_gap <= 100", f"{r['max_gap_ms']:.0f}", r["max_gap_ms"] <= 100)
    if (r := get("hololens2")) is not None:
        add("hololens2 fps >= 57", f"{r['fps']:.1f} at {r['stream']}", r["fps"] >= 57)
        add("hololens2 M2P p50 <= 35", f"{r['m2p_p50']:.1f}", r["m2p_p50"] <= 35)
        add("hololens2 M2P p95 <= 60", f"{r['m2p_p95']:.1f}", r["m2p_p95"] <= 60)
    if (r := get("vga")) is not None:
        add("vga fps >= 29.5 (30)", f"{r['fps']:.1f}", r["fps"] >= 29.5)
        add("vga M2P p50 <= 25", f"{r['m2p_p50']:.1f}", r["m2p_p50"] <= 25)
    if (r := get("loss2")) is not None:
        add("loss2 shown >= 95%", f"{r['shown_fraction'] * 100:.1f}%", r["shown_fraction"] >= 0.95)
        add("loss2 max_gap <= 300", f"{r['max_gap_ms']:.0f}", r["max_gap_ms"] <= 300)
        add("loss2 M2P p95 <= 80", f"{r['m2p_p95']:.1f}", r["m2p_p95"] <= 80)
        add("loss2 shown > 200 ms late <= 1%", f"{r['late_200'] * 100:.2f}%", r["late_200"] <= 0.01)
    if (r := get("cap3")) is not None:
        settle = _settle_s(r, 3000.0)
        add(
            "cap3 bitrate under cap within 5 s",
            "-" if settle is None else f"{settle:.0f} s",
            settle is not None and settle <= 5,
        )
        add("cap3 M2P p95 <= 120", f"{r['m2p_p95']:.1f}", r["m2p_p95"] <= 120)
        add("cap3 max_gap <= 1000", f"{r['max_gap_ms']:.0f}", r["max_gap_ms"] <= 1000)
    if (r := get("rtt80")) is not None:
        diff = abs((r["lookahead_p50"] or 0) - (r["m2p_p50"] or 0))
        add("rtt80 look-ahead within 10 ms of M2P", f"{r['lookahead_p50']:.1f} vs {r['m2p_p50']:.1f}", diff <= 10)
        if (b := get("rtt80_baseline")) is not None and b["reg_angle_mean"]:
            ratio = r["reg_angle_mean"] / b["reg_angle_mean"]
            add("rtt80 kalman <= 0.5x baseline", f"{ratio:.2f}x", ratio <= 0.5)
    if (r := get("blackout")) is not None:
        resume = r.get("resume_ms")
        add(
            "blackout resumes within 2 s, same session",
            f"{resume:.0f} ms, {r['sessions']} session(s)" if resume is not None else "never",
            resume is not None and resume <= 2000 and r["sessions"] == 1 and not r["aborted"],
        )
        add("blackout <= 3 frames > 500 ms late", str(r["late_500_after_blackout"]), r["late_500_after_blackout"] <= 3)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="measured seconds per condition (60)")
    ap.add_argument("--warmup", type=float, default=5.0, help="settle seconds left out (5)")
    ap.add_argument("--only", default=None, help="comma-separated condition names")
    ap.add_argument("--trace", type=Path, default=TRACE)
    ap.add_argument(
        "--poses-over",
        choices=("datachannel", "websocket"),
        default="datachannel",
        help="how the fake headset sends its poses (vvcast replay --poses-over; default datachannel)",
    )
    ap.add_argument("--out", type=Path, default=None, help="where the replay JSONs go (default: a temporary dir)")
    args = ap.parse_args(argv)
    if os.environ.get("VVCAST_NETNS") != "1":
        if os.geteuid() != 0 or shutil.which("unshare") is None:
            print("benchmarks.network: needs root and unshare (a loopback-only network namespace)", file=sys.stderr)
            return 2
        env = dict(os.environ, VVCAST_NETNS="1")
        script = 'ip link set lo up && exec "$@"'
        cmd = ["unshare", "-n", "sh", "-c", script, "sh", sys.executable, "-m", "benchmarks.network", *sys.argv[1:]]
        return subprocess.call(cmd, env=env, cwd=ROOT)
    out_dir = args.out or Path(tempfile.mkdtemp(prefix="vvcast-net-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    wanted = set(args.only.split(",")) if args.only else None
    results: dict[str, dict[str, Any]] = {}
    for c in CONDITIONS:
        if wanted and c.name not in wanted:
            continue
        _clear()
        r = run_condition(c, args, out_dir)
        results[c.name] = r
        brief = {k: v for k, v in r.items() if k != "bitrate_series"}
        print(json.dumps(brief, default=str), flush=True)
    (out_dir / "results.json").write_text(json.dumps(results, indent=1, default=str))
    print(f"\n{'condition':28} {'fps':>6} {'shown':>6} {'p50':>6} {'p95':>6} {'gap':>6} {'>200ms':>7} stream")
    for r in results.values():
        if "error" in r:
            print(f"{r['name']:28} ERROR {r['error']}")
            continue
        print(
            f"{r['name']:28} {r['fps']:6.1f} {r['shown_fraction'] * 100:5.1f}% {r['m2p_p50']:6.1f} {r['m2p_p95']:6.1f} "
            f"{r['max_gap_ms']:6.0f} {r['late_200'] * 100:6.2f}% {r['stream']}"
        )
    print()
    failed = 0
    for what, text, ok in verdicts(results):
        failed += ok is False
        print(f"{'PASS' if ok else 'FAIL'}  {what:45} {text}")
    print(f"\n(replay JSONs in {out_dir})")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
