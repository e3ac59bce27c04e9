"""End-to-end benchmark: `vvcast serve` + `vvcast replay` on loopback; the issue-4 targets; medians.

Runs everything inside a fresh network namespace that has only ``lo`` (re-executing itself under
``unshare -n``; needs root, or pass ``--no-netns``). For each trace and predictor it runs one replay of
``--duration`` seconds against one server (640x480, 30 fps, VP8, the demo asset unless told otherwise), then
``--concurrent`` replays at once, and prints per-run numbers, the medians over traces, and the targets:

- sustained >= 28 frames/s received (over a 60 s replay),
- M2P p50 <= 50 ms and p95 <= 80 ms,
- registration error with ``kalman`` <= 0.5x that with ``baseline`` (angle and position, medians over traces),
- ``--concurrent`` sessions at once: p95 M2P <= 120 ms.

CPU use of the server and of the replay processes (from /proc, in percent of one core) is printed beside each
run so a miss can be traced to where the time went. See benchmarks/e2e/README.md.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

from benchmarks.e2e.runs import Run, median_row, num, run_row, table, verdict

REPO = Path(__file__).resolve().parents[2]
DEFAULT_TRACES = REPO.parent / "shared" / "traces" / "hololens"
NETNS_MARK = "VVCAST_E2E_IN_NETNS"
CLK_TCK = os.sysconf("SC_CLK_TCK")

TARGET_FPS = 28.0
TARGET_M2P_P50_MS = 50.0
TARGET_M2P_P95_MS = 80.0
TARGET_RATIO = 0.5
TARGET_CONCURRENT_P95_MS = 120.0


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` and its waited-for children so far."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return sum(int(v) for v in fields[11:15]) / CLK_TCK  # utime stime cutime cstime


def _vvcast() -> list[str]:
    exe = REPO / ".venv" / "bin" / "vvcast"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "server.cli"]


def _wait_healthy(url: str, proc: subprocess.Popen, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise SystemExit(f"e2e: the server exited with code {proc.returncode} before it was healthy")
        try:
            with urllib.request.urlopen(url + "/healthz", timeout=1.0) as resp:
                if resp.status == 200:
                    return
        except (urllib.error.URLError, OSError):
            pass
        time.sleep(0.2)
    raise SystemExit(f"e2e: the server at {url} was not healthy within {timeout_s:.0f} s")


class Server:
    """`vvcast serve` as a child process."""

    def __init__(self, args: argparse.Namespace, log_path: Path) -> None:
        self.url = f"http://127.0.0.1:{args.port}"
        cmd = [
            *_vvcast(),
            "serve",
            "--host",
            "127.0.0.1",
            "--port",
            str(args.port),
            "--fps",
            str(args.fps),
            "--codec",
            args.codec,
        ]
        if args.asset:
            cmd += ["--asset", str(args.asset)]
        cmd += args.serve_arg
        self._log = log_path.open("w")
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=self._log, stderr=subprocess.STDOUT)
        _wait_healthy(self.url, self.proc, args.server_timeout)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()


def _replays(server: Server, jobs: list[tuple[str, Path, str]], args: argparse.Namespace, out: Path) -> list[Run]:
    """Run the replays in ``jobs`` ((label, trace, predictor)) at the same time; their outcomes."""
    procs = []
    server_cpu0 = _cpu_s(server.proc.pid)
    t0 = time.monotonic()
    for label, trace, predictor in jobs:
        json_path = out / f"{label}.json"
        cmd = [
            *_vvcast(),
            "replay",
            str(trace),
            "--url",
            server.url,
            "--predictor",
            predictor,
            "--codec",
            args.codec,
            "--duration",
            str(args.duration),
            "--start",
            str(args.start),
            "--width",
            str(args.width),
            "--height",
            str(args.height),
            "--json",
            str(json_path),
            "--quiet",
        ]
        log = (out / f"{label}.log").open("w")
        procs.append(
            (
                label,
                trace,
                predictor,
                json_path,
                log,
                subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT),
            )
        )
    runs = []
    cpu_by_pid: dict[int, float] = {}
    while any(p.poll() is None for *_, p in procs):
        for *_, p in procs:
            if p.poll() is None:
                cpu_by_pid[p.pid] = _cpu_s(p.pid)
        time.sleep(0.5)
    wall_s = time.monotonic() - t0
    server_cpu_s = _cpu_s(server.proc.pid) - server_cpu0
    load = os.getloadavg()[0]
    summaries = []
    for label, _, _, json_path, log, p in procs:
        log.close()
        if p.returncode != 0 or not json_path.exists():
            tail = (out / f"{label}.log").read_text()[-2000:]
            raise SystemExit(f"e2e: replay {label} failed with code {p.returncode}:\n{tail}")
        summaries.append(json.loads(json_path.read_text())["summary"])
    rendered = sum(s.get("frames_rendered_total") or 0 for s in summaries)
    for (label, trace, predictor, _, _, p), summary in zip(procs, summaries, strict=True):
        runs.append(
            Run(
                label,
                trace.stem,
                predictor,
                summary,
                100.0 * cpu_by_pid.get(p.pid, 0.0) / wall_s,
                100.0 * server_cpu_s / wall_s,
                1000.0 * server_cpu_s / rendered if rendered else None,
                load,
            )
        )
    return runs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "traces", nargs="*", type=Path, help=f"trace files (default: 1.csv 2.csv 3.csv in {DEFAULT_TRACES})"
    )
    parser.add_argument("--duration", type=float, default=60.0, help="seconds per replay (default 60)")
    parser.add_argument("--start", type=float, default=0.0, help="seconds into each trace to start (default 0)")
    parser.add_argument("--predictors", default="kalman,baseline", help="comma-separated (default %(default)s)")
    parser.add_argument("--concurrent", type=int, default=2, help="sessions at once in the last step (0: skip)")
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--codec", choices=("vp8", "h264"), default="vp8")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--asset", type=Path, default=None, help="asset for the server (default: the demo asset)")
    parser.add_argument("--port", type=int, default=8093)
    parser.add_argument(
        "--serve-arg",
        action="append",
        default=[],
        metavar="ARG",
        help="extra argument for `vvcast serve` (repeatable), e.g. --serve-arg=--bitrate-kbps=1500",
    )
    parser.add_argument("--server-timeout", type=float, default=60.0, help="seconds to wait for /healthz")
    parser.add_argument("--out", type=Path, default=None, help="folder for the JSON results (default: a temp dir)")
    parser.add_argument("--no-netns", action="store_true", help="run on the host's loopback, no namespace")
    args = parser.parse_args(argv)

    if not args.no_netns and os.environ.get(NETNS_MARK) != "1":
        if shutil.which("unshare") is None or shutil.which("ip") is None:
            raise SystemExit("e2e: needs `unshare` (util-linux) and `ip` (iproute2), or --no-netns")
        env = dict(os.environ, **{NETNS_MARK: "1"})
        cmd = [
            "unshare",
            "-n",
            "sh",
            "-c",
            'ip link set lo up && exec "$@"',
            "sh",
            sys.executable,
            "-m",
            "benchmarks.e2e.run_e2e",
            *(argv if argv is not None else sys.argv[1:]),
        ]
        return subprocess.call(cmd, env=env, cwd=REPO)

    traces = args.traces or [DEFAULT_TRACES / f"{i}.csv" for i in (1, 2, 3)]
    missing = [str(t) for t in traces if not t.is_file()]
    if missing:
        raise SystemExit(f"e2e: trace file(s) not found: {', '.join(missing)}")
    predictors = [p.strip() for p in args.predictors.split(",") if p.strip()]
    out = args.out or Path(tempfile.mkdtemp(prefix="vvcast-e2e-"))
    out.mkdir(parents=True, exist_ok=True)
    print(
        f"e2e: {len(traces)} trace(s) x {predictors}, {args.duration:.0f} s each, {args.width}x{args.height} "
        f"{args.codec} {args.fps:.0f} fps; results in {out}",
        flush=True,
    )

    server = Server(args, out / "server.log")
    runs: list[Run] = []
    concurrent: list[Run] = []
    try:
        for trace in traces:
            for predictor in predictors:
                label = f"{trace.stem}-{predictor}"
                (run,) = _replays(server, [(label, trace, predictor)], args, out)
                runs.append(run)
                print(table([run_row(run)]).splitlines()[-1], flush=True)
        if args.concurrent > 1:
            jobs = [
                (
                    f"x{args.concurrent}-{i}-{traces[i % len(traces)].stem}",
                    traces[i % len(traces)],
                    predictors[0],
                )
                for i in range(args.concurrent)
            ]
            concurrent = _replays(server, jobs, args, out)
    finally:
        server.close()

    print("\nper run (ms; angle deg; position mm; cpu % of one core):")
    print(table([run_row(r) for r in runs + concurrent]))
    print("\nmedians over traces:")
    med_rows, meds = [], {}
    for predictor in predictors:
        row, med = median_row("median", predictor, [r for r in runs if r.predictor == predictor])
        med_rows.append(row)
        meds[predictor] = med
    if concurrent:
        row, med = median_row(f"x{args.concurrent} sessions", predictors[0], concurrent)
        med_rows.append(row)
        meds["concurrent"] = med
    print(table(med_rows))

    main_pred = meds.get(predictors[0], {})
    print(f"\ntargets ({predictors[0]}, single session):")
    fps_ok = None if main_pred.get("fps") is None else main_pred["fps"] >= TARGET_FPS
    p50_ok = None if main_pred.get("m2p_p50") is None else main_pred["m2p_p50"] <= TARGET_M2P_P50_MS
    p95_ok = None if main_pred.get("m2p_p95") is None else main_pred["m2p_p95"] <= TARGET_M2P_P95_MS
    print(f"  fps >= {TARGET_FPS:.0f}: {num(main_pred.get('fps'))} {verdict(fps_ok)}")
    print(f"  M2P p50 <= {TARGET_M2P_P50_MS:.0f} ms: {num(main_pred.get('m2p_p50'))} {verdict(p50_ok)}")
    print(f"  M2P p95 <= {TARGET_M2P_P95_MS:.0f} ms: {num(main_pred.get('m2p_p95'))} {verdict(p95_ok)}")
    if "kalman" in meds and "baseline" in meds:
        for key, name in (("angle_mean", "angle"), ("pos_mean", "position")):
            k, b = meds["kalman"].get(key), meds["baseline"].get(key)
            ratio = k / b if k is not None and b else None
            ok = None if ratio is None else ratio <= TARGET_RATIO
            print(f"  registration error {name}, kalman/baseline <= {TARGET_RATIO}: {num(ratio, '.3f')} {verdict(ok)}")
    if concurrent:
        p95 = max((r.summary["m2p_ms"]["p95"] or float("inf")) for r in concurrent)
        print(
            f"  {args.concurrent} sessions, worst p95 M2P <= {TARGET_CONCURRENT_P95_MS:.0f} ms: {p95:.1f} "
            f"{verdict(p95 <= TARGET_CONCURRENT_P95_MS)}"
        )
    (out / "runs.json").write_text(
        json.dumps(
            {
                "runs": [r.__dict__ for r in runs],
                "concurrent": [r.__dict__ for r in concurrent],
                "medians": meds,
            },
            indent=1,
            default=str,
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
