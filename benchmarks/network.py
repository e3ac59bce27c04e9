"""Networks that are not loopback-perfect: `vvcast serve` + `vvcast replay` in a loopback-only network
namespace of their own, one condition at a time, and the issue's targets with PASS/FAIL.

    python -m benchmarks.network [--duration 60] [--warmup 5] [--only loss2,blackout] [--out DIR]

As root. The script re-runs itself under ``unshare -n`` (a new network namespace with only ``lo``, brought up), so
every rule it adds (``tc`` on ``lo``, ``iptables`` on the namespace's INPUT chain) is gone with the namespace; no
other address is touched. How each condition is made without ``netem`` (../shared/recipes/README.md), and what is
measured of it: headset/network_faults.py, shared with the CI-sized runs of tests/network.

Each condition is one replay of ``--duration`` seconds of a HoloLens trace, ``--warmup`` s left out, against a fresh
server; replay JSONs go to ``--out``. Conditions: the Quest-3-class and HoloLens-2-class stereo requests, whole eyes
and content boxes (``--content-viewport``: the frame rate each holds without the seen-picture score's capture, which
the score's own runs carry; benchmarks.seen_grid), today's 640x480 @ 30 VP8, and at 640x480 @ 30: 2 % loss each way, a
3 Mbit/s cap (at the HoloLens-2-class request, whose bitrate would otherwise climb past it), 80 ms round trip +- 10 ms
jitter (kalman and baseline), a 3 s blackout 20 s in.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

from headset.network_faults import (
    HOLOLENS2,
    QUEST3,
    VGA,
    Condition,
    Network,
    cap_rule,
    free_port,
    loss_rule,
    reexec_in_namespace,
    run_condition,
)
from headset.network_faults import settle_s as _settle_s

ROOT = Path(__file__).resolve().parent.parent
TRACE = ROOT.parent / "shared" / "traces" / "hololens" / "2.csv"
BLACKOUT_AT_S = 20.0
BLACKOUT_S = 3.0

CONDITIONS = [
    Condition("quest3", "2x 2064x2208 @ 72, H.264", QUEST3),
    Condition("hololens2", "2x 1440x936 @ 60, H.264", HOLOLENS2),
    Condition("quest3_boxes", "2x 2064x2208 @ 72, H.264, content boxes", [*QUEST3, "--content-viewport"]),
    Condition("hololens2_boxes", "2x 1440x936 @ 60, H.264, content boxes", [*HOLOLENS2, "--content-viewport"]),
    Condition("vga", "640x480 @ 30, VP8", VGA),
    Condition("loss2", "640x480 @ 30, 2% loss each way", VGA, [loss_rule(0.02)]),
    Condition("cap3", "2x 1440x936 @ 60, 3 Mbit/s cap", HOLOLENS2, [cap_rule(3)]),
    Condition("rtt80", "640x480 @ 30, RTT 80 +- 10 ms, kalman", VGA, delay_ms=40.0, jitter_ms=5.0, predictor="kalman"),
    Condition(
        "rtt80_baseline",
        "640x480 @ 30, RTT 80 +- 10 ms, baseline",
        VGA,
        delay_ms=40.0,
        jitter_ms=5.0,
        predictor="baseline",
    ),
    Condition(
        "blackout",
        f"640x480 @ 30, {BLACKOUT_S:g} s blackout",
        VGA,
        blackout_at_s=BLACKOUT_AT_S,
        blackout_s=BLACKOUT_S,
    ),
]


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
    for name, floor in (("quest3_boxes", 68), ("hololens2_boxes", 57)):
        if (r := get(name)) is not None:
            add(f"{name} fps >= {floor}", f"{r['fps']:.1f} at {r['stream']}", r["fps"] >= floor)
    if (r := get("vga")) is not None:
        add("vga fps >= 29.5 (30)", f"{r['fps']:.1f}", r["fps"] >= 29.5)
        add("vga M2P p50 <= 25", f"{r['m2p_p50']:.1f}", r["m2p_p50"] <= 25)
    if (r := get("loss2")) is not None:
        add("loss2 shown >= 95%", f"{r['shown_fraction'] * 100:.1f}%", r["shown_fraction"] >= 0.95)
        add("loss2 max_gap <= 300", f"{r['max_gap_ms']:.0f}", r["max_gap_ms"] <= 300)
        add("loss2 M2P p95 <= 80", f"{r['m2p_p95']:.1f}", r["m2p_p95"] <= 80)
        add("loss2 shown > 200 ms late <= 1%", f"{r['late_200'] * 100:.2f}%", r["late_200"] <= 0.01)
        if r.get("audio_abs_p95") is not None:
            add("loss2 sound |offset| p95 <= 40 ms", f"{r['audio_abs_p95']:.1f}", r["audio_abs_p95"] <= 40)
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
        if r.get("audio_matched") is not None:
            back, in_sync = r.get("audio_resume_ms"), r.get("audio_in_sync_ms")
            add(
                "blackout sound back within 1 s",
                "never" if back is None else f"{back:.0f} ms (first marker in sync at {_ms(in_sync)} ms)",
                back is not None and back <= 1000,
            )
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
    code = reexec_in_namespace("benchmarks.network", sys.argv[1:], ROOT)
    if code is not None:
        return code
    out_dir = args.out or Path(tempfile.mkdtemp(prefix="vvcast-net-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    wanted = set(args.only.split(",")) if args.only else None
    results: dict[str, dict[str, Any]] = {}
    for c in CONDITIONS:
        if wanted and c.name not in wanted:
            continue
        Network().clear()
        r = run_condition(
            c,
            args.trace,
            args.duration,
            args.warmup,
            out_dir,
            port=free_port(),
            cwd=ROOT,
            poses_over=args.poses_over,
        )
        results[c.name] = r
        brief = {k: v for k, v in r.items() if k != "bitrate_series"}
        print(json.dumps(brief, default=str), flush=True)
    (out_dir / "results.json").write_text(json.dumps(results, indent=1, default=str))
    print(
        f"\n{'condition':28} {'fps':>6} {'shown':>6} {'p50':>6} {'p95':>6} {'gap':>6} {'>200ms':>7} {'sound':>6} stream"
    )
    for r in results.values():
        if "error" in r:
            print(f"{r['name']:28} ERROR {r['error']}")
            continue
        print(
            f"{r['name']:28} {r['fps']:6.1f} {r['shown_fraction'] * 100:5.1f}% {r['m2p_p50']:6.1f} {r['m2p_p95']:6.1f} "
            f"{r['max_gap_ms']:6.0f} {r['late_200'] * 100:6.2f}% {_ms(r.get('audio_abs_p95')):>6} {r['stream']}"
        )
    print()
    failed = 0
    for what, text, ok in verdicts(results):
        failed += ok is False
        print(f"{'PASS' if ok else 'FAIL'}  {what:45} {text}")
    print(f"\n(replay JSONs in {out_dir})")
    return 1 if failed else 0


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value:.0f}"


if __name__ == "__main__":
    raise SystemExit(main())
