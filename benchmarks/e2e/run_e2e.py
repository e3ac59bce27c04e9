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
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
DEFAULT_TRACES = REPO.parent / "shared" / "traces" / "hololens"
NETNS_MARK = "VVCAST_E2E_IN_NETNS"
CLK_TCK = os.sysconf("SC_CLK_TCK")

TARGET_FPS = 28.0
TARGET_M2P_P50_MS = 50.0
TARGET_M2P_P95_MS = 80.0
TARGET_RATIO = 0.5
TARGET_CONCURRENT_P95_MS = 120.0


@dataclass
class Run:
    """One replay's outcome (its --json summary) and the CPU it and the server used."""

    label: str
    trace: str
    predictor: str
    summary: dict
    replay_cpu_pct: float
    server_cpu_pct: float
    server_cpu_ms_per_frame: float | None  # server CPU time per frame it rendered (all sessions of the step)
    load_1min: float  # the box's 1-minute load average at the end (other jobs show here)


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


def _num(v: float | None, spec: str = ".1f") -> str:
    return "-" if v is None else format(v, spec)


def _row(r: Run) -> list[str]:
    s = r.summary
    reg = s["registration_error"]
    split = s.get("m2p_split_ms") or {}
    stats = s.get("last_stats") or {}
    pos_mean = reg["position_m"]["mean"]
    return [
        r.label,
        r.predictor,
        str(s["frames"]),
        _num(s["fps"]),
        _num(s["m2p_ms"]["p50"]),
        _num(s["m2p_ms"]["p95"]),
        _num((split.get("pose_to_encoder") or {}).get("p50")),
        _num((split.get("encoder_to_shown") or {}).get("p50")),
        _num(reg["angle_deg"]["mean"], ".3f"),
        _num(reg["angle_deg"]["p95"], ".3f"),
        _num((s.get("prediction_error") or {}).get("angle_deg", {}).get("mean"), ".3f"),
        _num(None if pos_mean is None else pos_mean * 1000, ".2f"),
        _num((stats.get("render_ms") or {}).get("p50")),
        _num((stats.get("encode_ms") or {}).get("p50")),
        _num(stats.get("lookahead_ms")),
        _num((s.get("pose_send_late_ms") or {}).get("p95")),
        _num(r.server_cpu_pct, ".0f"),
        _num(r.server_cpu_ms_per_frame),
        _num(r.replay_cpu_pct, ".0f"),
        _num(r.load_1min),
    ]


HEADER = [
    "run",
    "predictor",
    "frames",
    "fps",
    "m2p p50",
    "m2p p95",
    "->enc p50",
    "enc->shown p50",
    "ang mean",
    "ang p95",
    "pred ang",
    "pos mean mm",
    "render p50",
    "encode p50",
    "lookahead",
    "late p95",
    "srv cpu%",
    "srv ms/frame",
    "rep cpu%",
    "load",
]


def _table(rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in [HEADER, *rows]) for i in range(len(HEADER))]
    lines = ["  ".join(h.rjust(w) for h, w in zip(HEADER, widths, strict=True))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(lines)


def _median(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return statistics.median(vals) if vals else None


def _median_row(label: str, predictor: str, runs: list[Run]) -> tuple[list[str], dict]:
    def pick(path: list[str]) -> float | None:
        vals = []
        for r in runs:
            v = r.summary
            for key in path:
                v = v.get(key) if isinstance(v, dict) else None
            vals.append(v)
        return _median(vals)

    med = {
        "frames": pick(["frames"]),
        "fps": pick(["fps"]),
        "m2p_p50": pick(["m2p_ms", "p50"]),
        "m2p_p95": pick(["m2p_ms", "p95"]),
        "to_encoder_p50": pick(["m2p_split_ms", "pose_to_encoder", "p50"]),
        "to_shown_p50": pick(["m2p_split_ms", "encoder_to_shown", "p50"]),
        "angle_mean": pick(["registration_error", "angle_deg", "mean"]),
        "angle_p95": pick(["registration_error", "angle_deg", "p95"]),
        "pred_angle_mean": pick(["prediction_error", "angle_deg", "mean"]),
        "pos_mean": pick(["registration_error", "position_m", "mean"]),
        "render": pick(["last_stats", "render_ms", "p50"]),
        "encode": pick(["last_stats", "encode_ms", "p50"]),
        "lookahead": pick(["last_stats", "lookahead_ms"]),
        "late_p95": pick(["pose_send_late_ms", "p95"]),
        "srv": _median([r.server_cpu_pct for r in runs]),
        "srv_ms_per_frame": _median([r.server_cpu_ms_per_frame for r in runs]),
        "rep": _median([r.replay_cpu_pct for r in runs]),
        "load": _median([r.load_1min for r in runs]),
    }
    row = [
        label,
        predictor,
        _num(med["frames"], ".0f"),
        _num(med["fps"]),
        _num(med["m2p_p50"]),
        _num(med["m2p_p95"]),
        _num(med["to_encoder_p50"]),
        _num(med["to_shown_p50"]),
        _num(med["angle_mean"], ".3f"),
        _num(med["angle_p95"], ".3f"),
        _num(med["pred_angle_mean"], ".3f"),
        _num(None if med["pos_mean"] is None else med["pos_mean"] * 1000, ".2f"),
        _num(med["render"]),
        _num(med["encode"]),
        _num(med["lookahead"]),
        _num(med["late_p95"]),
        _num(med["srv"], ".0f"),
        _num(med["srv_ms_per_frame"]),
        _num(med["rep"], ".0f"),
        _num(med["load"]),
    ]
    return row, med


def _verdict(ok: bool | None) -> str:
    return "n/a" if ok is None else ("PASS" if ok else "MISS")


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
            str(Path(__file__).resolve()),
            *(argv if argv is not None else sys.argv[1:]),
        ]
        return subprocess.call(cmd, env=env)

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
                print(_table([_row(run)]).splitlines()[-1], flush=True)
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
    print(_table([_row(r) for r in runs + concurrent]))
    print("\nmedians over traces:")
    med_rows, meds = [], {}
    for predictor in predictors:
        row, med = _median_row("median", predictor, [r for r in runs if r.predictor == predictor])
        med_rows.append(row)
        meds[predictor] = med
    if concurrent:
        row, med = _median_row(f"x{args.concurrent} sessions", predictors[0], concurrent)
        med_rows.append(row)
        meds["concurrent"] = med
    print(_table(med_rows))

    main_pred = meds.get(predictors[0], {})
    print(f"\ntargets ({predictors[0]}, single session):")
    fps_ok = None if main_pred.get("fps") is None else main_pred["fps"] >= TARGET_FPS
    p50_ok = None if main_pred.get("m2p_p50") is None else main_pred["m2p_p50"] <= TARGET_M2P_P50_MS
    p95_ok = None if main_pred.get("m2p_p95") is None else main_pred["m2p_p95"] <= TARGET_M2P_P95_MS
    print(f"  fps >= {TARGET_FPS:.0f}: {_num(main_pred.get('fps'))} {_verdict(fps_ok)}")
    print(f"  M2P p50 <= {TARGET_M2P_P50_MS:.0f} ms: {_num(main_pred.get('m2p_p50'))} {_verdict(p50_ok)}")
    print(f"  M2P p95 <= {TARGET_M2P_P95_MS:.0f} ms: {_num(main_pred.get('m2p_p95'))} {_verdict(p95_ok)}")
    if "kalman" in meds and "baseline" in meds:
        for key, name in (("angle_mean", "angle"), ("pos_mean", "position")):
            k, b = meds["kalman"].get(key), meds["baseline"].get(key)
            ratio = k / b if k is not None and b else None
            ok = None if ratio is None else ratio <= TARGET_RATIO
            print(
                f"  registration error {name}, kalman/baseline <= {TARGET_RATIO}: {_num(ratio, '.3f')} {_verdict(ok)}"
            )
    if concurrent:
        p95 = max((r.summary["m2p_ms"]["p95"] or float("inf")) for r in concurrent)
        print(
            f"  {args.concurrent} sessions, worst p95 M2P <= {TARGET_CONCURRENT_P95_MS:.0f} ms: {p95:.1f} "
            f"{_verdict(p95 <= TARGET_CONCURRENT_P95_MS)}"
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
