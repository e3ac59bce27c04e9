"""Score a saved run and write the result (used by ``vvcast replay --score`` after its run and by ``vvcast score``):
the run's JSON gains ``seen_frames`` (one record per sample: its eyes' scores, or why it was not scored) and
``summary.seen`` (headset.score.scoring.summarize_seen), written atomically."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from headset.records import finite_only
from headset.score.capture import write_atomically
from headset.score.runfile import METHODS, ScoreInputError, check_asset, load_run_json, load_score_data
from headset.score.scoring import ScoreOptions, score_run, summarize_seen


def rescore(
    run_path: Path,
    out_path: Path | None = None,
    asset_path: Path | None = None,
    options: ScoreOptions | None = None,
    run: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Score the run at ``run_path`` (its JSON object given as ``run``, or read) and write it with its score to
    ``out_path`` (default: the run itself); the written object. ScoreInputError on bad input (nothing written)."""
    options = options or ScoreOptions()
    if options.reprojection is not None and options.reprojection not in METHODS:
        raise ScoreInputError(run_path, f"reprojection {options.reprojection!r}: choose from {', '.join(METHODS)}")
    run = load_run_json(run_path) if run is None else run
    data = load_score_data(run_path)
    asset = check_asset(data, asset_path)
    method = options.reprojection or str(data.header.get("reprojection", "rotation"))
    t0 = time.perf_counter()
    results = score_run(data, asset, options)
    score_s = time.perf_counter() - t0
    seen = summarize_seen(results, data, score_s, method, run["summary"].get("window_s"))
    out = dict(run)
    out["summary"] = dict(run["summary"]) | {"seen": seen}
    out["seen_frames"] = results
    target = out_path or run_path
    target.parent.mkdir(parents=True, exist_ok=True)
    write_atomically(target, json.dumps(finite_only(out), indent=1, allow_nan=False) + "\n")
    return out


def format_seen(seen: dict[str, Any]) -> str:
    """The score's lines for the text summary."""

    def fmt(value: float | None, spec: str) -> str:
        return "-" if value is None else format(value, spec)

    missing = ", ".join(f"{k} x{v}" for k, v in sorted(seen.get("not_scored", {}).items())) or "none"
    return (
        f"  seen picture ({seen['reprojection']} reprojection, {seen['frames_scored']} of {seen['samples']} samples "
        f"x {seen['eyes']} eyes, {fmt(seen.get('frames_per_minute'), '.0f')}/min): FLIP mean "
        f"{fmt(seen['flip_mean'], '.4f')}, PSNR-Y {fmt(seen['psnr_db'], '.2f')} dB, holes "
        f"{fmt(seen['holes_pct'], '.2f')} %, registration p50 {fmt(seen['reg_px_p50'], '.1f')} / p95 "
        f"{fmt(seen['reg_px_p95'], '.1f')} px; not scored: {missing}; scored in {seen['score_s']:.1f} s"
    )
