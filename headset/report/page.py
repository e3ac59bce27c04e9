"""A replay's report: one self-contained HTML page (``vvcast replay --report``, ``vvcast report``) with the summary
table and figures over time, for one run or several side by side (docs/replay.md, "Report").

A run is what ``vvcast replay --json`` writes (``frames``, ``summary``, ``stats``). :func:`timeline` turns one into
time series on one axis, seconds since the replay's first pose (the client clock): per shown frame M2P and its
stages, look-ahead, registration error and the error without prediction; the gaps between shown frames; the
server's ``stats`` (bitrate, frames sent, drops, stream settings) and the events (reconnects, network conditions).
:mod:`headset.report.figures` draws them (matplotlib); this module builds the table and the page. The
figures are PNGs inside the page (``data:`` URLs), so the page is one file to keep or send.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from headset.report.runs import (  # noqa: F401 - the report's API is the runs' too
    GAP_FRAME_PERIODS,
    ReportError,
    Run,
    Span,
    Timeline,
    _describe_stream,
    _get,
    _network_label,
    _num,
    label_runs,
    load_run,
    run_from_json,
    timeline,
)
from headset.report.seen import seen_panel


@dataclass(frozen=True)
class Row:
    """One line of the summary table: a value per run, from the summary (``key`` a dotted path) or derived."""

    key: str
    label: str
    kind: str = "num"  # "num" (with ``digits`` and ``scale`` for display) or "text"
    digits: int = 1
    scale: float = 1.0  # display = value * scale (e.g. m -> mm); data-value keeps the JSON's own number
    lower_is_better: bool | None = None
    derive: Callable[[Run], Any] | None = None


def _mean_stats(key: str) -> Callable[[Run], Any]:
    def get(run: Run) -> Any:
        values = [_num(m.get(key)) for m in run.stats if isinstance(m, dict)]
        values = [v for v in values if math.isfinite(v)]
        return float(np.mean(values)) if values else None

    return get


def _ratio_of(num: str, den: str) -> Callable[[Run], Any]:
    def get(run: Run) -> Any:
        a, b = _num(_get(run.summary, num)), _num(_get(run.summary, den))
        return a / b if math.isfinite(a) and math.isfinite(b) and b > 0 else None

    return get


def _count(key: str) -> Callable[[Run], Any]:
    def get(run: Run) -> Any:
        value = run.summary.get(key)
        return len(value) if isinstance(value, list | dict) else None

    return get


def _lat(run: Run) -> Any:
    lat = run.summary.get("lat_ms")
    return "measured M2P" if lat is None else f"fixed {lat:g} ms"


def _size(run: Run) -> Any:
    s = run.summary
    return f"{s['width']}x{s['height']}" if s.get("width") and s.get("height") else None


def _errors_total(run: Run) -> Any:
    errors = run.summary.get("server_errors")
    return sum(errors.values()) if isinstance(errors, dict) else None


ROWS: tuple[Row, ...] = (
    Row("predictor", "predictor", "text"),
    Row("trace", "trace", "text"),
    Row("codec", "codec", "text"),
    Row("size", "frame size", "text", derive=_size),
    Row("server_fps", "server frame rate (fps)", digits=0),
    Row("lat_ms", "look-ahead", "text", derive=_lat),
    Row("network", "network condition", "text", derive=lambda r: _network_label(r.summary)),
    Row(
        "stream",
        "stream settings",
        "text",
        derive=lambda r: _describe_stream(r.summary.get("stream")) if r.summary.get("stream") is not None else None,
    ),
    Row("window_s", "measured window (s)"),
    Row("frames", "frames shown", digits=0, lower_is_better=False),
    Row("fps", "frames shown per second", lower_is_better=False),
    Row("frames_measured", "frames measured (tag read)", digits=0),
    Row("frames_untagged", "frames with an unreadable tag", digits=0, lower_is_better=True),
    Row("max_gap_ms", "longest gap between shown frames (ms)", lower_is_better=True),
    Row("m2p_ms.p50", "M2P p50 (ms)", lower_is_better=True),
    Row("m2p_ms.p95", "M2P p95 (ms)", lower_is_better=True),
    Row("m2p_ms.mean", "M2P mean (ms)", lower_is_better=True),
    Row("m2p_split_ms.pose_to_encoder.p50", "pose -> encoder p50 (ms)", lower_is_better=True),
    Row("m2p_split_ms.pose_to_encoder.p95", "pose -> encoder p95 (ms)", lower_is_better=True),
    Row("m2p_split_ms.encoder_to_shown.p50", "encoder -> shown p50 (ms)", lower_is_better=True),
    Row("m2p_split_ms.encoder_to_shown.p95", "encoder -> shown p95 (ms)", lower_is_better=True),
    Row("registration_error.angle_deg.mean", "registration error, angle mean (deg)", digits=3, lower_is_better=True),
    Row("registration_error.angle_deg.p95", "registration error, angle p95 (deg)", digits=3, lower_is_better=True),
    Row(
        "registration_error.position_m.mean",
        "registration error, position mean (mm)",
        digits=2,
        scale=1000.0,
        lower_is_better=True,
    ),
    Row(
        "registration_error.position_m.p95",
        "registration error, position p95 (mm)",
        digits=2,
        scale=1000.0,
        lower_is_better=True,
    ),
    Row("unpredicted_error.angle_deg.mean", "without prediction, angle mean (deg)", digits=3),
    Row("unpredicted_error.position_m.mean", "without prediction, position mean (mm)", digits=2, scale=1000.0),
    Row(
        "ratio.angle",
        "registration / no prediction, angle",
        digits=2,
        lower_is_better=True,
        derive=_ratio_of("registration_error.angle_deg.mean", "unpredicted_error.angle_deg.mean"),
    ),
    Row(
        "ratio.position",
        "registration / no prediction, position",
        digits=2,
        lower_is_better=True,
        derive=_ratio_of("registration_error.position_m.mean", "unpredicted_error.position_m.mean"),
    ),
    Row(
        "prediction_error.angle_deg.mean",
        "prediction error at the aimed time, angle mean (deg)",
        digits=3,
        lower_is_better=True,
    ),
    Row(
        "prediction_error.position_m.mean",
        "prediction error at the aimed time, position mean (mm)",
        digits=2,
        scale=1000.0,
        lower_is_better=True,
    ),
    Row("seen.flip_mean", "seen picture: FLIP mean", digits=4, lower_is_better=True),
    Row("seen.psnr_db", "seen picture: PSNR-Y (dB)", digits=2, lower_is_better=False),
    Row("seen.holes_pct", "seen picture: holes (% of the content)", digits=2, lower_is_better=True),
    Row("seen.reg_px_p50", "seen picture: registration p50 (px)", lower_is_better=True),
    Row("seen.reg_px_p95", "seen picture: registration p95 (px)", lower_is_better=True),
    Row("seen.frames_scored", "seen picture: samples scored", digits=0),
    Row("audio.matched", "sound: markers matched with their frames", digits=0, lower_is_better=False),
    Row("audio.offset_ms_p50", "sound - picture offset p50 (ms, > 0: late)"),
    Row("audio.abs_offset_ms_p95", "sound - picture |offset| p95 (ms)", lower_is_better=True),
    Row("audio.drift_ms", "sound - picture drift over the run (ms)"),
    Row("bitrate_kbps", "bitrate mean (kbit/s, server stats)", digits=0, derive=_mean_stats("bitrate_kbps")),
    Row("sessions", "sessions", digits=0, derive=_count("sessions")),
    Row("reconnects", "reconnects", digits=0, lower_is_better=True, derive=_count("reconnects")),
    Row("poses_sent", "poses sent", digits=0),
    Row("poses_unsent", "poses not sent (no session up)", digits=0, lower_is_better=True),
    Row("pose_send_late_ms.p95", "pose sent late p95 (ms, this client)", lower_is_better=True),
    Row("server_errors", "server errors", digits=0, lower_is_better=True, derive=_errors_total),
    Row("aborted", "aborted", "text"),
)


def row_value(row: Row, run: Run) -> Any:
    """The row's value for ``run`` as in its JSON (None when the run does not have it)."""
    value = row.derive(run) if row.derive is not None else _get(run.summary, row.key)
    if row.kind == "num":
        v = _num(value)
        return v if math.isfinite(v) else None
    return None if value is None or value == "" else str(value)


def _display(row: Row, value: Any, digits: int | None = None) -> str:
    if value is None:
        return "&ndash;"
    if row.kind == "text":
        return html.escape(value)
    return f"{value * row.scale:.{row.digits if digits is None else digits}f}"


def _diff_cell(row: Row, value: Any, first: Any) -> str:
    if row.kind != "num" or value is None or first is None:
        return '<td class="diff">&ndash;</td>' if row.kind == "num" else '<td class="diff"></td>'
    d = value - first
    text = f"{'+' if d > 0 else ''}{d * row.scale:.{row.digits}f}"
    if first != 0:
        text += f" ({'+' if d > 0 else ''}{100.0 * d / abs(first):.0f}%)"
    cls = "diff"
    if row.lower_is_better is not None and d != 0:
        cls += " better" if (d < 0) == row.lower_is_better else " worse"
    return f'<td class="{cls}" data-diff="{d!r}">{text}</td>'


def summary_table(runs: Sequence[Run]) -> str:
    """The summary table: one column per run and, for each run after the first, its difference to the first."""
    head = ["<th>measure</th>"] + [f"<th>{html.escape(r.label)}</th>" for r in runs]
    head += [f"<th>{html.escape(r.label)} &minus; {html.escape(runs[0].label)}</th>" for r in runs[1:]]
    body = []
    for row in ROWS:
        values = [row_value(row, r) for r in runs]
        if all(v is None for v in values):
            continue
        cells = [f"<th>{html.escape(row.label)}</th>"]
        for i, v in enumerate(values):
            data = "" if v is None else f' data-value="{html.escape(json.dumps(v))}"'
            cells.append(f'<td class="{row.kind}" data-key="{row.key}" data-run="{i}"{data}>{_display(row, v)}</td>')
        cells += [_diff_cell(row, v, values[0]) for v in values[1:]]
        body.append(f'<tr data-key="{row.key}">' + "".join(cells) + "</tr>")
    return (
        '<table id="summary"><thead><tr>'
        + "".join(head)
        + "</tr></thead>\n<tbody>\n"
        + "\n".join(body)
        + "\n</tbody></table>"
    )


# ------------------------------------------------------------------------------------------------------- page

_STYLE = """
body { font-family: sans-serif; margin: 1.5em auto; max-width: 1400px; color: #222; padding: 0 1em; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 2px 8px; }
thead th { background: #eee; }
tbody th { text-align: left; font-weight: normal; background: #fafafa; }
td.num, td.diff { text-align: right; font-variant-numeric: tabular-nums; }
td.better { color: #060; } td.worse { color: #a00; }
figure { margin: 1em 0 2em; } img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #555; max-width: 1100px; }
.runs li { margin: 0.2em 0; } code { font-size: 0.95em; }
"""

#: (figure id, caption) in page order; report_figures draws each
FIGURES: tuple[tuple[str, str], ...] = (
    (
        "m2p_stages",
        "M2P per shown frame, split at the server's encoder input: pose -> encoder (the pose's age at the frame "
        "tick, the render and the colour conversion) and encoder -> shown (encode, RTP, network, decode, and the wait "
        "for the display's next refresh, when the replay reports the frame shown). The line is the M2P; the grey "
        "band the warm-up, left out of the table.",
    ),
    (
        "lookahead",
        "Look-ahead the server predicted each frame with against the M2P it then had: where the M2P is above the "
        "look-ahead the frame was shown later than the server aimed for.",
    ),
    (
        "registration",
        "Registration error per shown frame (the rendered-for pose against the true pose at the shown time), "
        "angle and position, with the error the same frame would have had without prediction (the pose it was "
        "rendered from) for scale.",
    ),
    (
        "gaps",
        "Gaps between consecutive shown frames (log scale; marked: longer than "
        f"{GAP_FRAME_PERIODS:g} frame periods), and frames shown per second (1 s bins) with the server's frames "
        "sent and dropped per second from its stats.",
    ),
    (
        "bitrate",
        "Video bitrate (the server's stats; dashed: its quality controller's target), and the stream settings when "
        "the server reports them (stats.quality: size, frame rate and scale relative to their first value, each "
        "change marked); else summary.stream as text.",
    ),
)


def _run_list(runs: Sequence[Run]) -> str:
    items = []
    for r in runs:
        s = r.summary
        bits = [
            f"trace <code>{html.escape(str(s.get('trace') or '?'))}</code>",
            f"server <code>{html.escape(str(s.get('url') or '?'))}</code>",
            f"predictor {html.escape(str(s.get('predictor') or '?'))}",
        ]
        if r.source:
            bits.append(f"file <code>{html.escape(r.source)}</code>")
        if s.get("aborted"):
            bits.append(f"<b>aborted</b>: {html.escape(str(s['aborted']))}")
        items.append(f"<li><b>{html.escape(r.label)}</b>: {', '.join(bits)}</li>")
    return '<ul class="runs">' + "".join(items) + "</ul>"


def render_html(runs: Sequence[Run], figures: dict[str, bytes], title: str | None = None) -> str:
    """The page: the runs, the summary table, every figure (PNG bytes by figure id) inline."""
    title = title or (
        f"vvcast replay: {runs[0].label}" if len(runs) == 1 else "vvcast replays: " + " vs ".join(r.label for r in runs)
    )
    parts = [
        "<!DOCTYPE html>",
        f'<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>',
        f"<style>{_STYLE}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        _run_list(runs),
        "<h2>Summary</h2>",
        "<p>Over each run's measured window (after its warm-up, docs/replay.md). Times are on the replay's clock; "
        + (
            "each column after the runs is that run minus the first (green: better, red: worse)."
            if len(runs) > 1
            else ""
        )
        + "</p>",
        summary_table(runs),
        "<h2>Over time</h2>",
        "<p>Seconds since each run's first pose; reconnects (red) and network conditions (orange) shaded where "
        "the run had them.</p>",
    ]
    for fig_id, caption in FIGURES:
        png = figures.get(fig_id)
        if png is None:
            continue
        src = "data:image/png;base64," + base64.b64encode(png).decode("ascii")
        parts.append(
            f'<figure id="fig-{fig_id}"><img id="img-{fig_id}" src="{src}" alt="{html.escape(fig_id)}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>"
        )
    parts.append(seen_panel(runs))
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def write_report(runs: Sequence[Run], out: Path, title: str | None = None) -> Path:
    """Write the report of ``runs`` (labelled here when they have no label) to ``out``; returns ``out``."""
    from headset.report import figures as report_figures  # matplotlib: loaded only when a report is asked for

    if not runs:
        raise ReportError("no runs to report")
    label_runs(runs)
    timelines = [timeline(r) for r in runs]
    figures = report_figures.draw_all(runs, timelines)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(render_html(runs, figures, title), encoding="utf-8")
    return out
