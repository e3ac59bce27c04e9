"""One end-to-end run's record and the benchmark's table (benchmarks/e2e/run_e2e.py): each replay's row, the
median rows of a step, the verdicts."""

from __future__ import annotations

import statistics
from dataclasses import dataclass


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


def num(v: float | None, spec: str = ".1f") -> str:
    return "-" if v is None else format(v, spec)


def run_row(r: Run) -> list[str]:
    s = r.summary
    reg = s["registration_error"]
    split = s.get("m2p_split_ms") or {}
    stats = s.get("last_stats") or {}
    pos_mean = reg["position_m"]["mean"]
    return [
        r.label,
        r.predictor,
        str(s["frames"]),
        num(s["fps"]),
        num(s["m2p_ms"]["p50"]),
        num(s["m2p_ms"]["p95"]),
        num((split.get("pose_to_encoder") or {}).get("p50")),
        num((split.get("encoder_to_shown") or {}).get("p50")),
        num(reg["angle_deg"]["mean"], ".3f"),
        num(reg["angle_deg"]["p95"], ".3f"),
        num((s.get("prediction_error") or {}).get("angle_deg", {}).get("mean"), ".3f"),
        num(None if pos_mean is None else pos_mean * 1000, ".2f"),
        num((stats.get("render_ms") or {}).get("p50")),
        num((stats.get("encode_ms") or {}).get("p50")),
        num(stats.get("lookahead_ms")),
        num((s.get("pose_send_late_ms") or {}).get("p95")),
        num(r.server_cpu_pct, ".0f"),
        num(r.server_cpu_ms_per_frame),
        num(r.replay_cpu_pct, ".0f"),
        num(r.load_1min),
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


def table(rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in [HEADER, *rows]) for i in range(len(HEADER))]
    lines = ["  ".join(h.rjust(w) for h, w in zip(HEADER, widths, strict=True))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(lines)


def median(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return statistics.median(vals) if vals else None


def median_row(label: str, predictor: str, runs: list[Run]) -> tuple[list[str], dict]:
    def pick(path: list[str]) -> float | None:
        vals = []
        for r in runs:
            v = r.summary
            for key in path:
                v = v.get(key) if isinstance(v, dict) else None
            vals.append(v)
        return median(vals)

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
        "srv": median([r.server_cpu_pct for r in runs]),
        "srv_ms_per_frame": median([r.server_cpu_ms_per_frame for r in runs]),
        "rep": median([r.replay_cpu_pct for r in runs]),
        "load": median([r.load_1min for r in runs]),
    }
    row = [
        label,
        predictor,
        num(med["frames"], ".0f"),
        num(med["fps"]),
        num(med["m2p_p50"]),
        num(med["m2p_p95"]),
        num(med["to_encoder_p50"]),
        num(med["to_shown_p50"]),
        num(med["angle_mean"], ".3f"),
        num(med["angle_p95"], ".3f"),
        num(med["pred_angle_mean"], ".3f"),
        num(None if med["pos_mean"] is None else med["pos_mean"] * 1000, ".2f"),
        num(med["render"]),
        num(med["encode"]),
        num(med["lookahead"]),
        num(med["late_p95"]),
        num(med["srv"], ".0f"),
        num(med["srv_ms_per_frame"]),
        num(med["rep"], ".0f"),
        num(med["load"]),
    ]
    return row, med


def verdict(ok: bool | None) -> str:
    return "n/a" if ok is None else ("PASS" if ok else "MISS")
