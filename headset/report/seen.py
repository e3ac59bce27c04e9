"""The report's seen-picture panel (docs/replay.md, "Seen-picture score"): for each run scored with ``--score`` (or
``vvcast score``), its score over time (FLIP mean and PSNR-Y per sample, both eyes' mean) and its worst frames by
FLIP as side-by-side images (reference at the true pose | shown | FLIP map), read from the previews the score left in
``RUN.score/views/``. Runs without a score get a line saying so."""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from headset.report.runs import Run

#: worst frames shown per run
WORST_FRAMES = 3
FLIP_COLOUR = "#8172b3"
PSNR_COLOUR = "#937860"


def _scored(run: Run) -> list[dict[str, Any]]:
    return [f for f in run.data.get("seen_frames") or [] if f.get("eyes")]


def _mean(eyes: list[dict[str, Any]], key: str) -> float:
    values = [e[key] for e in eyes if e.get(key) is not None]
    return float(np.mean(values)) if values else float("nan")


def _start_ms(run: Run) -> float:
    clock = run.summary.get("clock") or {}
    return float(clock.get("client_start_ms") or 0.0)


def plot_seen(runs: Sequence[Run]) -> bytes | None:
    """FLIP mean and PSNR-Y per scored sample over time (s since the first pose), one column per scored run."""
    from matplotlib.figure import Figure

    from headset.report.figures import COLUMN_W_IN, _png

    scored = [r for r in runs if _scored(r)]
    if not scored:
        return None
    fig = Figure(figsize=(max(7.0, COLUMN_W_IN * len(scored)), 4.6), layout="constrained")
    axes = np.asarray(fig.subplots(2, len(scored), sharex="col", sharey="row", squeeze=False))
    for j, run in enumerate(scored):
        frames = _scored(run)
        t_s = np.array([(f["display_ms"] - _start_ms(run)) / 1000.0 for f in frames])
        flip = np.array([_mean(f["eyes"], "flip_mean") for f in frames])
        psnr = np.array([_mean(f["eyes"], "psnr_db") for f in frames])
        axes[0, j].plot(t_s, flip, ".-", color=FLIP_COLOUR, lw=0.8, ms=4)
        axes[1, j].plot(t_s, psnr, ".-", color=PSNR_COLOUR, lw=0.8, ms=4)
        axes[0, j].set_title(run.label, fontsize=11)
        axes[1, j].set_xlabel("time since the first pose (s)")
        for ax in axes[:, j]:
            ax.grid(True, alpha=0.3)
    axes[0, 0].set_ylabel("FLIP mean (lower: better)")
    axes[1, 0].set_ylabel("PSNR-Y (dB)")
    axes[0, 0].set_ylim(bottom=0.0)
    return _png(fig)


def _worst(run: Run) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """The run's worst scored eyes by FLIP (by PSNR when FLIP was left out), worst first."""
    eyes = [(f, e) for f in _scored(run) for e in f["eyes"] if e.get("preview")]
    with_flip = [x for x in eyes if x[1].get("flip_mean") is not None]
    if with_flip:
        return sorted(with_flip, key=lambda x: -x[1]["flip_mean"])[:WORST_FRAMES]
    return sorted(eyes, key=lambda x: x[1].get("psnr_db") or 0.0)[:WORST_FRAMES]


def _image(folder: Path | None, name: str) -> str | None:
    if folder is None:
        return None
    path = folder / name
    try:
        data = path.read_bytes()
    except OSError:
        return None
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _fmt(value: Any, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def _folder(run: Run) -> Path | None:
    if not run.source:
        return None
    from headset.score.capture import score_folder

    return score_folder(Path(run.source))


def _run_section(run: Run) -> str:
    seen = run.summary.get("seen")
    label = html.escape(run.label)
    if not isinstance(seen, dict):
        return f"<p><b>{label}</b>: not scored (vvcast replay --score, or vvcast score RUN.json).</p>"
    missing = ", ".join(f"{html.escape(str(k))} x{v}" for k, v in sorted((seen.get("not_scored") or {}).items()))
    parts = [
        f"<h3>{label}</h3>",
        f"<p>{seen.get('frames_scored')} of {seen.get('samples')} samples scored, {seen.get('eyes')} eyes each, "
        f"{html.escape(str(seen.get('reprojection')))} reprojection; FLIP mean {_fmt(seen.get('flip_mean'), '.4f')}, "
        f"PSNR-Y {_fmt(seen.get('psnr_db'), '.2f')} dB, holes {_fmt(seen.get('holes_pct'), '.2f')} %, registration "
        f"p50 {_fmt(seen.get('reg_px_p50'), '.1f')} / p95 {_fmt(seen.get('reg_px_p95'), '.1f')} px"
        + (f"; not scored: {missing}" if missing else "")
        + "</p>",
    ]
    folder = _folder(run)
    for frame, eye in _worst(run):
        src = _image(folder, eye["preview"])
        caption = (
            f"frame {frame.get('frame')}, eye {eye['preview'].rsplit('-e', 1)[-1].split('.')[0]}, shown "
            f"{(frame['display_ms'] - _start_ms(run)) / 1000.0:.2f} s (held {frame.get('held_periods') or 0} "
            f"periods): FLIP {_fmt(eye.get('flip_mean'), '.4f')}, PSNR-Y {_fmt(eye.get('psnr_db'), '.2f')} dB, "
            f"holes {_fmt(eye.get('holes_pct'), '.2f')} %, registration {_fmt(eye.get('reg_px'), '.1f')} px"
        )
        if src is None:
            parts.append(f"<p>{html.escape(caption)} (preview {html.escape(eye['preview'])} not found)</p>")
        else:
            parts.append(
                f'<figure class="worst"><img src="{src}" alt="reference, shown, FLIP map">'
                f"<figcaption>{html.escape(caption)}</figcaption></figure>"
            )
    return "\n".join(parts)


def seen_panel(runs: Sequence[Run]) -> str:
    """The page's section for the seen-picture score ("" when no run was scored)."""
    if not any(isinstance(r.summary.get("seen"), dict) for r in runs):
        return ""
    parts = [
        '<h2 id="seen">Seen picture</h2>',
        "<p>The picture the headset displayed, rebuilt from the decoded frame with the client's reprojection, "
        "against the same content drawn at the true head pose of the display time at the eye's full size "
        "(docs/replay.md, \u201cSeen-picture score\u201d). Worst frames: reference | shown | FLIP map (magma: "
        "brighter is a larger perceived difference).</p>",
    ]
    png = plot_seen(runs)
    if png is not None:
        src = "data:image/png;base64," + base64.b64encode(png).decode("ascii")
        parts.append(
            f'<figure id="fig-seen"><img id="img-seen" src="{src}" alt="seen-picture score over time">'
            "<figcaption>FLIP mean and PSNR-Y of each scored sample (both eyes' mean) over time.</figcaption></figure>"
        )
    parts.extend(_run_section(r) for r in runs)
    return "\n".join(parts)
