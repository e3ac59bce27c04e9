"""Where the server's CPU time and its interpreter lock go, by stage, for 1 and for K sessions.

    python -m benchmarks.profile_stages [--sessions 1 4] [--duration 40] [--keep DIR] [--native]

For each session count K it starts ``vvcast serve`` (640x480 @ 30, VP8, ``--no-adapt``) as its own process, K fake
headsets (``vvcast replay`` of ../shared/traces/hololens/1..K.csv, as processes of their own), waits ``--warmup``
seconds for them to stream, then samples the SERVER process (and any processes it starts) with py-spy for
``--duration`` seconds, two passes at once:

- all samples of running threads (py-spy leaves idle threads out): where the CPU goes;
- ``--gil``: only the thread holding the interpreter lock at each sample: what of it holds the lock.

Each collapsed stack is put into a stage by benchmarks/profile_rules.py (pose handling, prediction, render,
read-back and conversion, encode, packetisation, SRTP, SCTP, DTLS, stats, the event loop's overhead, ...). The table
gives, per stage: its share of the CPU pass's samples; % of a core, that share of the CPU the sampled (Python)
threads used by /proc over the same seconds (so a sampler that falls behind on a loaded box does not shrink it);
and % of the wall time it held the interpreter lock (GIL samples / rate x duration). Threads that never run Python
(Mesa's llvmpipe rasterisers, codec threads) are invisible to py-spy: their CPU is read from /proc per thread and
listed by thread name under the table. The fake headsets' own CPU is printed too (they share the box).

Both passes use py-spy's ``--nonblocking`` (the server is not paused 100 times a second, and two samplers can
watch one process). ``--native`` adds C frames to the CPU pass, to read which library a stage's time is in; py-spy
unwinds native stacks only with the process paused, so that pass then stops the server at every sample: its frame
rate falls and the GIL pass sees a stopped process, so take the table's numbers without it. py-spy needs ptrace
rights on the server (root, or CAP_SYS_PTRACE in a container).

Read on a quiet box: py-spy counts a runnable thread that waits for a core as running, and a thread preempted while
it holds the interpreter lock as holding it, so on a loaded box the shares lean towards the threads that wait
longest and the lock column can exceed the Python threads' own CPU. ``--processes N`` passes the option to
``vvcast serve``; every worker is sampled, and the lock column is then the sum of the workers' own locks.
"""

from __future__ import annotations

import argparse
import json
import linecache
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import threading
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

from benchmarks.proc_cpu import descendants, stat_cpu_s
from benchmarks.profile_rules import STAGES, WAITING, Stack, classify, parse_collapsed, tally
from benchmarks.stress import REPO, TRACES, Server

SERVE_ARGS = ("--no-adapt", "--codec", "vp8", "--width", "640", "--height", "480", "--fps", "30")


def _py_spy() -> str:
    found = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
    if not Path(found).exists():
        raise SystemExit("py-spy not found: pip install -e '.[test]' -c constraints.txt")
    return found


@dataclass
class ThreadClock:
    """Samples /proc every ``every_s`` seconds while running: the CPU seconds each thread of the watched
    processes used since the start (threads born later count from zero), and each fake headset's own CPU."""

    server_pid: int
    headsets: list[int]
    every_s: float = 0.5
    first: dict[tuple[int, int], float] = field(default_factory=dict)
    last: dict[tuple[int, int], tuple[str, float]] = field(default_factory=dict)
    headset_first: dict[int, float] = field(default_factory=dict)
    headset_last: dict[int, float] = field(default_factory=dict)
    _stop: threading.Event = field(default_factory=threading.Event)
    _started: bool = False

    def _poll(self) -> None:
        for pid in descendants(self.server_pid):
            for task in Path(f"/proc/{pid}/task").glob("*"):
                got = stat_cpu_s(task / "stat")
                if got is None:
                    continue
                key = (pid, int(task.name))
                self.first.setdefault(key, got[1] if not self._started else 0.0)
                self.last[key] = got
        for pid in self.headsets:
            got = stat_cpu_s(Path(f"/proc/{pid}/stat"))
            if got is not None:
                self.headset_first.setdefault(pid, got[1])
                self.headset_last[pid] = got[1]
        self._started = True

    def run(self) -> None:
        while not self._stop.is_set():
            self._poll()
            self._stop.wait(self.every_s)

    def start(self) -> threading.Thread:
        t = threading.Thread(target=self.run, daemon=True)
        t.start()
        return t

    def stop(self, thread: threading.Thread) -> None:
        self._poll()
        self._stop.set()
        thread.join()

    def by_thread(self) -> dict[int, tuple[str, float]]:
        """thread id -> (name, CPU seconds in the window)."""
        return {tid: (name, s - self.first[(pid, tid)]) for (pid, tid), (name, s) in self.last.items()}

    def headset_cpu_s(self) -> float:
        return sum(self.headset_last[p] - self.headset_first[p] for p in self.headset_last)


@dataclass
class Pass:
    """One py-spy recording and what it said on stderr."""

    name: str
    path: Path
    proc: subprocess.Popen
    log: Path

    def wait(self, timeout_s: float) -> str:
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        text = self.log.read_text(errors="replace")
        if self.proc.returncode != 0 or not self.path.exists():
            raise SystemExit(f"py-spy {self.name} pass failed (exit {self.proc.returncode}): {text.strip()[-300:]}")
        return text


def _record(name: str, pid: int, out: Path, args: argparse.Namespace, *flags: str) -> Pass:
    log = out.with_suffix(".log")
    cmd = [_py_spy(), "record", "--pid", str(pid), "--format", "raw", "--rate", str(args.rate)]
    cmd += ["--duration", str(int(round(args.duration))), "--subprocesses", "--threads", "--output", str(out)]
    with log.open("wb") as f:
        proc = subprocess.Popen([*cmd, *flags], stdout=f, stderr=subprocess.STDOUT)
    return Pass(name, out, proc, log)


def _replay(url: str, trace: Path, out: Path, seconds: float) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "server.cli", "replay", str(trace), "--url", url, "--json", str(out), "--quiet"]
    cmd += ["--duration", f"{seconds:g}", "--no-adapt", "--codec", "vp8"]
    return subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)


@dataclass
class Profile:
    """What one session count gave: samples by stage for both passes, CPU by thread, the headsets' results."""

    sessions: int
    duration_s: float
    rate_hz: float
    cpu: dict[str, int]
    gil: dict[str, int]
    python_cpu_s: float
    native_threads: dict[str, float]
    headset_cpu_s: float
    replays: list[dict]
    behind: list[str]
    gil_by_process: dict[int, int] = field(default_factory=dict)

    def rows(self) -> list[tuple[str, float, float, float]]:
        """(stage, % of samples, % of a core, % holding the GIL) for every stage seen."""
        total = sum(self.cpu.values()) or 1
        ticks = self.rate_hz * self.duration_s
        cores = 100.0 * self.python_cpu_s / self.duration_s
        out = []
        for stage in STAGES:
            n, g = self.cpu.get(stage, 0), self.gil.get(stage, 0)
            if n or g:
                out.append((stage, 100.0 * n / total, cores * n / total, 100.0 * g / ticks))
        return out


def _native_name(name: str, process_name: str) -> str:
    """A thread's group in the table: its name without the number (llvmpipe-0 -> llvmpipe); threads a library
    started without a name of their own carry the process's."""
    if name == process_name:
        return f"unnamed ({name}: codec and library threads)"
    return name.rstrip("0123456789").rstrip("-_:$") or name


_SOURCE_ROOTS = (REPO, *(Path(p) for p in dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "stdlib"))))


def source_line(short: str, line: int) -> str:
    """The text of a sampled line, its file as py-spy shortens it (relative to the checkout, site-packages or the
    standard library)."""
    for root in _SOURCE_ROOTS:
        path = root / short
        if path.is_file():
            return linecache.getline(str(path), line)
    return ""


def _wait_sessions(url: str, k: int, within_s: float) -> None:
    """Until the server's /healthz counts ``k`` open sessions, so that sampling starts with every headset in."""
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url + "/healthz", timeout=2) as r:
                if json.loads(r.read()).get("sessions", 0) >= k:
                    return
        except (OSError, ValueError):
            pass
        time.sleep(0.25)
    raise SystemExit(f"the {k} fake headset(s) did not all open a session within {within_s:g} s")


def _gil_by_process(stacks: list[Stack]) -> dict[int, int]:
    """GIL samples (waits left out) by process id: each worker process has an interpreter lock of its own."""
    out: dict[int, int] = {}
    for st in stacks:
        m = re.match(r"process (\d+)", st.process)
        if m and classify(st.frames, st.thread_name, source_line) != WAITING:
            out[int(m.group(1))] = out.get(int(m.group(1)), 0) + st.count
    return out


def profile(k: int, args: argparse.Namespace, work: Path) -> Profile:
    traces = [TRACES / f"{i}.csv" for i in range(1, k + 1)]
    extra = ("--processes", str(args.processes)) if args.processes else ()
    server = Server(work / f"serve-{k}.log", *SERVE_ARGS, *extra)
    outs = [work / f"replay-{k}-{i}.json" for i in range(1, k + 1)]
    replays: list[subprocess.Popen] = []
    try:
        for trace, out in zip(traces, outs, strict=True):
            replays.append(_replay(server.url, trace, out, args.warmup + args.duration + 5.0))
        _wait_sessions(server.url, k, within_s=90.0)
        time.sleep(args.warmup)
        clock = ThreadClock(server.proc.pid, [p.pid for p in replays])
        ticker = clock.start()
        cpu_flags = ("--native",) if args.native else ("--nonblocking",)
        passes = [
            _record("CPU", server.proc.pid, work / f"cpu-{k}.txt", args, *cpu_flags),
            _record("GIL", server.proc.pid, work / f"gil-{k}.txt", args, "--gil", "--nonblocking"),
        ]
        logs = [p.wait(args.duration * 4 + 30) for p in passes]
        clock.stop(ticker)
        for p in replays:
            p.wait(args.warmup + args.duration + 120)
    finally:
        for p in replays:
            if p.poll() is None:
                p.terminate()
        server.close()
    cpu_stacks = parse_collapsed(passes[0].path.read_text())
    gil_stacks = parse_collapsed(passes[1].path.read_text())
    sampled = {s.thread_id for s in cpu_stacks} | {s.thread_id for s in gil_stacks}
    python_cpu_s, native = 0.0, {}
    threads = clock.by_thread()
    listing = [{"tid": t, "name": n, "cpu_s": round(s, 3), "ran_python": t in sampled} for t, (n, s) in threads.items()]
    (work / f"threads-{k}.json").write_text(json.dumps(listing, indent=1))
    process_name = threads.get(server.proc.pid, ("", 0.0))[0]
    for tid, (name, s) in threads.items():
        if tid in sampled:
            python_cpu_s += s
        elif s > 0:
            group = _native_name(name, process_name)
            native[group] = native.get(group, 0.0) + s
    cpu = tally(cpu_stacks, source_line)
    gil = tally(gil_stacks, source_line)
    for counts in (cpu, gil):
        counts.pop(WAITING, None)
    results = []
    for o in outs:
        results.append(json.loads(o.read_text())["summary"] if o.exists() else {})
    behind = [
        f"{p.name}: {line.strip()}"
        for p, log in zip(passes, logs, strict=True)
        for line in log.splitlines()
        if "behind" in line
    ]
    return Profile(
        k,
        args.duration,
        args.rate,
        dict(cpu),
        dict(gil),
        python_cpu_s,
        native,
        clock.headset_cpu_s(),
        results,
        behind[-2:],
        _gil_by_process(gil_stacks),
    )


def _fmt(v: float | None, spec: str = ".1f") -> str:
    return "-" if v is None else format(v, spec)


def report(p: Profile) -> str:
    lines = [f"## {p.sessions} session(s): {p.duration_s:g} s sampled at {p.rate_hz:g} Hz", ""]
    lines += ["| stage | % of samples | % of a core | % holding the GIL |", "| --- | --- | --- | --- |"]
    rows = p.rows()
    for stage, share, core, gil in rows:
        lines.append(f"| {stage} | {share:.1f} | {core:.1f} | {gil:.1f} |")
    lines.append(
        f"| **all Python threads** | 100 | {100 * p.python_cpu_s / p.duration_s:.1f} | {sum(r[3] for r in rows):.1f} |"
    )
    lines += ["", "threads py-spy never saw running Python (/proc), % of a core:"]
    for name, s in sorted(p.native_threads.items(), key=lambda kv: -kv[1]):
        lines.append(f"- {name}: {100 * s / p.duration_s:.1f}")
    total = p.python_cpu_s + sum(p.native_threads.values())
    lines.append(
        f"server process in all: {100 * total / p.duration_s:.1f} % of a core; the {p.sessions} fake "
        f"headset(s): {100 * p.headset_cpu_s / p.duration_s:.1f} % of a core; box: {os.cpu_count()} cores"
    )
    for i, s in enumerate(p.replays, start=1):
        m2p = s.get("m2p_ms") or {}
        lines.append(
            f"- headset {i}: {_fmt(s.get('fps'))} fps, M2P p95 {_fmt(m2p.get('p95'), '.0f')} ms, longest "
            f"gap {_fmt(s.get('max_gap_ms'), '.0f')} ms"
        )
    if len(p.gil_by_process) > 1:
        ticks = p.rate_hz * p.duration_s
        held = ", ".join(f"pid {pid} {100 * n / ticks:.1f} %" for pid, n in sorted(p.gil_by_process.items()))
        lines.append(f"interpreter lock held, each process its own: {held}")
    lines += [f"(sampler: {b})" for b in p.behind]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.profile_stages", description=__doc__.split("\n")[0])
    parser.add_argument("--sessions", type=int, nargs="+", default=[1, 4], help="session counts (default 1 4)")
    parser.add_argument("--duration", type=float, default=40.0, help="seconds sampled per count (default 40)")
    parser.add_argument("--warmup", type=float, default=6.0, help="seconds of streaming before sampling (default 6)")
    parser.add_argument("--rate", type=int, default=100, help="samples per second (default 100)")
    parser.add_argument("--native", action="store_true", help="C frames in the CPU pass (pauses the server)")
    parser.add_argument("--processes", help="pass --processes N|auto to vvcast serve (its workers are sampled too)")
    parser.add_argument("--keep", type=Path, help="keep the raw collapsed stacks, logs and replays' JSON here")
    args = parser.parse_args(argv)
    bad = [k for k in args.sessions if k < 1] + ([args.duration] if args.duration < 1 else [])
    if bad or args.rate < 1 or args.warmup < 0:
        parser.error("--sessions and --rate take whole numbers >= 1, --duration >= 1 s and --warmup >= 0 s")
    missing = [TRACES / f"{i}.csv" for i in range(1, max(args.sessions) + 1) if not (TRACES / f"{i}.csv").exists()]
    if missing:
        parser.error(f"no trace {missing[0]} (--sessions {max(args.sessions)} needs HoloLens traces 1..N)")
    _py_spy()
    with tempfile.TemporaryDirectory(prefix="vvcast-profile-") as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        for k in args.sessions:
            p = profile(k, args, work)
            print(report(p), flush=True)
            print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
