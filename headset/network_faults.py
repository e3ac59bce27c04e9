"""Networks that are not loopback-perfect, for a replay: `vvcast serve` and `vvcast replay` in a loopback-only
network namespace, with loss, a bandwidth cap, a blackout or delay and jitter on its ``lo``, and what each did to the
stream. Used by ``python -m benchmarks.network`` (long runs, PASS/FAIL) and tests/network (CI-sized runs).

This kernel has no ``netem``, so:

- loss: ``iptables -A INPUT -i lo -m statistic --mode random --probability P -j DROP`` (on ``lo`` every packet
  crosses INPUT once: P in each direction);
- bandwidth cap: ``tc qdisc add dev lo root tbf rate R burst 32kbit latency 50ms``;
- blackout: ``iptables -I INPUT -i lo -j DROP`` for the blackout's length, then ``-D``;
- delay and jitter: every packet through ``NFQUEUE`` and a small holder (``netfilterqueue``, in this process, so
  only where this process is inside the namespace), each held for ``delay +- jitter`` ms (uniform).

Every command runs through ``wrap`` (for example ``["ip", "netns", "exec", NAME]``; empty when this process is
itself inside the namespace, as the benchmark is under ``unshare -n``), so no rule reaches the machine's network.
"""

from __future__ import annotations

import contextlib
import heapq
import json
import os
import random
import shutil
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from headset.records import percentile

VGA = ["--width", "640", "--height", "480", "--codec", "vp8"]
HOLOLENS2 = ["--views", "2", "--eye-size", "1440x936", "--fps", "60", "--codec", "h264"]
QUEST3 = ["--views", "2", "--eye-size", "2064x2208", "--fps", "72", "--codec", "h264"]
AUDIO_IN_SYNC_MS = 40.0  # a marker this close to its frame's showing is in sync (the sound's bar: p95 of |offset|)
BLOCK_ALL = ["iptables", "-I", "INPUT", "-i", "lo", "-j", "DROP"]
UNBLOCK_ALL = ["iptables", "-D", "INPUT", "-i", "lo", "-j", "DROP"]


def loss_rule(probability: float) -> list[str]:
    """Drop each packet with ``probability`` (0-1), in each direction."""
    return ["iptables", "-A", "INPUT", "-i", "lo", "-m", "statistic", "--mode", "random", "--probability",
            f"{probability:g}", "-j", "DROP"]  # fmt: skip


def cap_rule(rate_mbit: float) -> list[str]:
    """A token-bucket cap of ``rate_mbit`` Mbit/s on ``lo``."""
    return ["tc", "qdisc", "add", "dev", "lo", "root", "tbf", "rate", f"{rate_mbit:g}mbit", "burst", "32kbit",
            "latency", "50ms"]  # fmt: skip


@dataclass
class Condition:
    """One replay under one network condition. ``blackout_at_s`` (s after the replay starts) and ``blackout_s``: a
    blackout of every packet; None: none."""

    name: str
    what: str
    replay: list[str]
    setup: list[list[str]] = field(default_factory=list)  # commands before the replay (or at ``setup_at_s``)
    #: when ``setup`` applies, s after the replay starts (a loss that must not meet the session's set-up); None:
    #: before the replay starts
    setup_at_s: float | None = None
    delay_ms: float | None = None  # NFQUEUE one-way delay (each direction)
    jitter_ms: float = 0.0
    blackout_at_s: float | None = None
    blackout_s: float = 3.0
    predictor: str | None = None
    serve: list[str] = field(default_factory=list)  # more `vvcast serve` options


@dataclass
class Network:
    """Where the commands run: ``wrap`` prefixes every command (empty: this process's own namespace)."""

    wrap: list[str] = field(default_factory=list)

    def run(self, cmd: list[str]) -> None:
        out = subprocess.run([*self.wrap, *cmd], capture_output=True, text=True)
        if out.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed: {out.stderr.strip()}")

    def clear(self) -> None:
        """Every rule gone: the INPUT chain flushed, the root qdisc deleted (absent ones are fine)."""
        for cmd in (["iptables", "-F", "INPUT"], ["tc", "qdisc", "del", "dev", "lo", "root"]):
            subprocess.run([*self.wrap, *cmd], capture_output=True)


class Delayer:
    """Hold each queued packet for delay +- jitter ms (uniform), then accept it, in order of release. One per
    process (queue 1 is bound once and never unbound: unbinding while ``run`` blocks hangs; the namespace goes with
    the process); :meth:`get` changes the delay for the next condition."""

    _instance: Delayer | None = None

    @classmethod
    def get(cls, delay_ms: float, jitter_ms: float) -> Delayer:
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
        threading.Thread(target=self._release, daemon=True).start()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        with contextlib.suppress(Exception):
            self.nfq.run()

    def _packet(self, pkt: Any) -> None:
        due = time.monotonic() + self.delay_s + random.uniform(-self.jitter_s, self.jitter_s)
        with self._lock:
            self._n += 1
            heapq.heappush(self._heap, (due, self._n, pkt))
            self._lock.notify()

    def _release(self) -> None:
        while True:
            with self._lock:
                while not self._heap:
                    self._lock.wait(0.1)
                due, _, pkt = self._heap[0]
                wait = due - time.monotonic()
                if wait > 0:
                    self._lock.wait(wait)
                    continue
                heapq.heappop(self._heap)
            pkt.accept()


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now, for :func:`run_condition`'s server."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def reexec_in_namespace(module: str, argv: list[str], cwd: Path) -> int | None:
    """Run ``python -m module argv`` again in a loopback-only network namespace of its own (``unshare -n``, ``lo``
    brought up; every rule added there goes with it) and return its exit code; None when this process already is
    that run (``VVCAST_NETNS=1``); 2, after one line on stderr, without root or ``unshare``."""
    if os.environ.get("VVCAST_NETNS") == "1":
        return None
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        print(f"{module}: needs root and unshare (a loopback-only network namespace)", file=sys.stderr)
        return 2
    env = dict(os.environ, VVCAST_NETNS="1")
    script = 'ip link set lo up && exec "$@"'
    return subprocess.call(
        ["unshare", "-n", "sh", "-c", script, "sh", sys.executable, "-m", module, *argv], env=env, cwd=cwd
    )


def _wait_listening(log: Path, serve: subprocess.Popen, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if "listening on" in log.read_text(errors="replace"):
            return
        if serve.poll() is not None:
            raise RuntimeError(f"vvcast serve exited with {serve.returncode}: {log.read_text()[-2000:]}")
        time.sleep(0.2)
    raise RuntimeError(f"vvcast serve did not listen within {timeout_s:g} s: {log.read_text()[-2000:]}")


def run_condition(
    c: Condition,
    trace: Path,
    duration_s: float,
    warmup_s: float,
    out_dir: Path,
    *,
    port: int,
    cwd: Path,
    network: Network | None = None,
    poses_over: str = "datachannel",
    nice: bool = True,
    after_s: float = 90.0,
) -> dict[str, Any]:
    """Serve on ``port`` (127.0.0.1 in the namespace), apply ``c``, replay ``trace`` for ``warmup_s +
    duration_s`` s, and :func:`measure` it; ``{"name", "what", "error"}`` when the replay wrote no JSON. The replay's
    JSON goes to ``out_dir/NAME.json``, the server's log to ``NAME.serve.log``. ``nice``: server and replay run
    under ``nice`` (below this process, whose NFQUEUE delayer must keep its timing). ``after_s``: how long the
    replay may take past its trace (connecting, and a ``--score`` run's scoring) before it is killed."""
    net = network or Network()
    py = sys.executable
    niced = ["nice"] if nice else []
    log = out_dir / f"{c.name}.serve.log"
    serve = subprocess.Popen(
        # the server's defaults (heartbeat 3 s, idle timeout 5 s): a 3 s blackout must not end the session
        [*net.wrap, *niced, py, "-m", "server.cli", "serve", "--port", str(port), *c.serve],
        cwd=cwd,
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,  # its "listening on" line is on stdout
    )
    try:
        _wait_listening(log, serve)
        if c.setup_at_s is None:
            for cmd in c.setup:
                net.run(cmd)
        if c.delay_ms is not None:
            Delayer.get(c.delay_ms, c.jitter_ms)
            net.run(["iptables", "-A", "INPUT", "-i", "lo", "-j", "NFQUEUE", "--queue-num", "1"])
        out = out_dir / f"{c.name}.json"
        cmd = [py, "-m", "server.cli", "replay", str(trace), "--url", f"http://127.0.0.1:{port}",
               "--duration", str(duration_s + warmup_s), "--warmup", str(warmup_s), "--json", str(out), "--quiet",
               "--poses-over", poses_over, *c.replay]  # fmt: skip
        if c.predictor:
            cmd += ["--predictor", c.predictor]
        replay = subprocess.Popen([*net.wrap, *niced, *cmd], cwd=cwd, stderr=subprocess.PIPE, text=True)
        started = time.monotonic()
        blackout_ms = None
        if c.setup_at_s is not None:
            time.sleep(c.setup_at_s)
            for rule in c.setup:
                net.run(rule)
        if c.blackout_at_s is not None:
            time.sleep(max(0.0, started + c.blackout_at_s - time.monotonic()))
            start = time.monotonic() * 1000.0
            net.run(BLOCK_ALL)
            time.sleep(c.blackout_s)
            net.run(UNBLOCK_ALL)
            blackout_ms = (start, time.monotonic() * 1000.0)
        try:
            _, err = replay.communicate(timeout=duration_s + warmup_s + after_s)
        except subprocess.TimeoutExpired:
            replay.kill()
            _, err = replay.communicate()
        if not out.exists():
            return {"name": c.name, "what": c.what, "error": (err or "no output")[-300:]}
        return measure(c, json.loads(out.read_text()), blackout_ms)
    finally:
        net.clear()  # the NFQUEUE rule first: packets then flow straight again (what is still held is accepted)
        serve.terminate()
        with contextlib.suppress(subprocess.TimeoutExpired):
            serve.wait(10)
        if serve.poll() is None:
            serve.kill()
            serve.wait()


def measure(c: Condition, data: dict[str, Any], blackout_ms: tuple[float, float] | None) -> dict[str, Any]:
    """What the replay ``data`` (its JSON) says of the condition: rate, shown fraction, M2P, gaps, pose ages, the
    bitrate and quality series, and after a blackout how soon frames came back (ms on the replay's clock, which is
    this machine's monotonic clock)."""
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
        # of the frames the server announced (their metadata came), how many were shown: the network's share alone
        "shown_of_rendered": s["frames_received_total"] / max(s["frames_rendered_total"], 1),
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
        "lookahead_p50": median([f["lookahead_ms"] for f in frames if f.get("lookahead_ms") is not None]),
        "aborted": s.get("aborted"),
        "sessions": len(s.get("sessions") or []),
    }
    stats = data.get("stats") or []
    rates = [(st["server_ms"], (st.get("quality") or {}).get("bitrate_kbps"), st.get("bitrate_kbps")) for st in stats]
    out["bitrate_series"] = rates
    # the quality controller's state each second: (server ms, scale, fps, why it last changed)
    out["quality_series"] = [
        (st["server_ms"], q.get("scale"), q.get("fps"), q.get("reason"))
        for st in stats
        if (q := st.get("quality") or {})
    ]
    audio = s.get("audio") or {}
    out["audio_abs_p95"] = audio.get("abs_offset_ms_p95")  # the sound's sync (None: no sound)
    out["audio_matched"] = audio.get("matched")
    if blackout_ms is not None:
        back = blackout_ms[1]
        # the first marker heard in sync after the blackout (markers come every half second: an upper bound on
        # when the sound came back in step)
        # the sound's first frame after the outage (the receiver's hand-over), and the first marker heard in sync
        # after it (markers come every half second, and their match needs the frames' metadata, which comes over
        # the WebSocket: TCP's backed-off retransmissions bring it later than the video)
        begun = blackout_ms[0]
        resumed = [t for t, _ in audio.get("resumes") or [] if t > begun]
        out["audio_resume_ms"] = (min(resumed) - back) if resumed else None
        in_sync = [t for t, o in audio.get("marker_offsets") or [] if t > back and abs(o) <= AUDIO_IN_SYNC_MS]
        out["audio_in_sync_ms"] = (min(in_sync) - back) if in_sync else None
        after = sorted(f["shown_ms"] for f in data["frames"] if f["shown_ms"] > back)
        out["resume_ms"] = (after[0] - back) if after else None
        out["late_500_after_blackout"] = sum(
            1 for f in data["frames"] if back < f["shown_ms"] <= hi and (f.get("m2p_ms") or 0) > 500
        )
    return out


def median(values: list[float]) -> float | None:
    values = sorted(values)
    return values[len(values) // 2] if values else None


def settle_s(result: dict[str, Any], cap_kbps: float) -> float | None:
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
