"""A replay's report: one self-contained HTML page (``vvcast replay --report``, ``vvcast report``) with the summary
table and figures over time, for one run or several side by side (docs/replay.md, "Report").

A run is what ``vvcast replay --json`` writes (``frames``, ``summary``, ``stats``). :func:`timeline` turns one into
time series on one axis, seconds since the replay's first pose (the client clock): per shown frame M2P and its
stages, look-ahead, registration error and the error without prediction; the gaps between shown frames; the
server's ``stats`` (bitrate, frames sent, drops, stream settings) and the events (reconnects, network conditions).
:mod:`server.headset.report_figures` draws them (matplotlib); this module builds the table and the page. The
figures are PNGs inside the page (``data:`` URLs), so the page is one file to keep or send.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: a gap between two shown frames longer than this many frame periods is marked (a freeze the viewer sees)
GAP_FRAME_PERIODS = 3.0


class ReportError(ValueError):
    """A file that is not a replay's JSON, or cannot be read; ``str()`` names it and says why."""


@dataclass
class Run:
    """One replay: its JSON (``frames``, ``summary``, ``stats``) and the label it has in the report."""

    data: dict[str, Any]
    label: str = ""
    source: str | None = None  # the file it came from

    @property
    def summary(self) -> dict[str, Any]:
        return self.data.get("summary") or {}

    @property
    def frames(self) -> list[dict[str, Any]]:
        return self.data.get("frames") or []

    @property
    def stats(self) -> list[dict[str, Any]]:
        return self.data.get("stats") or []


def load_run(path: Path, label: str | None = None) -> Run:
    """Read a replay's JSON (``vvcast replay --json``); :class:`ReportError` when it is not one."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ReportError(f"cannot read {path}: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ReportError(f"{path}: not JSON ({exc})") from None
    return run_from_json(data, label=label, source=str(path))


def run_from_json(data: Any, label: str | None = None, source: str | None = None) -> Run:
    """A :class:`Run` from a replay's JSON object; :class:`ReportError` when it does not look like one."""
    where = source or "the run"
    if not isinstance(data, dict) or not isinstance(data.get("summary"), dict):
        raise ReportError(f"{where}: not a replay's JSON (vvcast replay --json): no 'summary' object")
    if not isinstance(data.get("frames", []), list) or not isinstance(data.get("stats", []), list):
        raise ReportError(f"{where}: not a replay's JSON: 'frames' and 'stats' must be lists")
    return Run(data=data, label=label or "", source=source)


def label_runs(runs: Sequence[Run]) -> None:
    """Give each run without a label one that tells it from the others: the predictor, then whatever else differs
    (trace, codec, size, network, look-ahead), else its file name or its number."""
    keys: list[tuple[str, Callable[[dict[str, Any]], Any]]] = [
        ("predictor", lambda s: s.get("predictor")),
        ("trace", lambda s: s.get("trace")),
        ("codec", lambda s: s.get("codec")),
        ("size", lambda s: f"{s.get('width')}x{s.get('height')}" if s.get("width") else None),
        ("network", lambda s: _network_label(s)),
        ("lat", lambda s: None if s.get("lat_ms") is None else f"lat {s['lat_ms']:g} ms"),
    ]
    values = [[str(get(r.summary) or "") for _, get in keys] for r in runs]
    differing = [i for i in range(len(keys)) if len({v[i] for v in values}) > 1]
    shown = [0, *[i for i in differing if i != 0]]
    for n, (run, vals) in enumerate(zip(runs, values, strict=True)):
        if run.label:
            continue
        parts = [vals[i] for i in shown if vals[i]]
        run.label = " · ".join(parts) or (Path(run.source).stem if run.source else f"run {n + 1}")
    labels = [r.label for r in runs]
    count: dict[str, int] = {}
    for n, run in enumerate(runs):  # still the same: add the file name, else a number
        if labels.count(run.label) > 1:
            count[labels[n]] = count.get(labels[n], 0) + 1
            base = Path(run.source).stem if run.source else ""
            run.label = f"{labels[n]} ({base})" if base else f"{labels[n]} #{count[labels[n]]}"


def _network_label(summary: dict[str, Any]) -> str | None:
    net = summary.get("network")
    if isinstance(net, str):
        return net
    if isinstance(net, dict):
        return str(net.get("what") or net.get("label") or "") or None
    return None


# ------------------------------------------------------------------------------------------------ time series


@dataclass
class Span:
    """An event over time (s since the first pose): a reconnect (lost -> back) or a network condition."""

    start_s: float
    end_s: float | None  # None: until the end of the run
    kind: str  # "reconnect" or "network"
    label: str


@dataclass
class Timeline:
    """One run on one time axis, seconds since its first pose (client clock); NaN where a frame has no value."""

    t0_ms: float
    end_s: float
    warmup_s: float
    frame_period_ms: float
    # per measured (tagged) frame, in shown order
    t_s: np.ndarray
    m2p_ms: np.ndarray
    pose_to_encoder_ms: np.ndarray
    encoder_to_shown_ms: np.ndarray
    lookahead_ms: np.ndarray
    angle_deg: np.ndarray
    position_m: np.ndarray
    unpredicted_angle_deg: np.ndarray
    unpredicted_position_m: np.ndarray
    has_unpredicted: bool
    # the gaps between consecutive shown frames: the later frame's time, the gap (ms)
    gap_t_s: np.ndarray
    gap_ms: np.ndarray
    # frames shown per second, in 1 s bins: the bins' centres
    fps_t_s: np.ndarray
    fps: np.ndarray
    # the server's stats messages (client clock via their clock offset)
    stats_t_s: np.ndarray
    bitrate_kbps: np.ndarray
    server_fps: np.ndarray
    drops_per_s: np.ndarray  # frames the server dropped (stale + late) since the previous stats, per second
    # the quality controller's target bitrate (stats.quality.bitrate_kbps), at the stats' times; NaN without one
    target_kbps: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # (t_s, the SETTING_KEYS of stats.quality) at the first and at each change
    settings: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    settings_note: str | None = None  # the stream settings for the whole run (summary.stream), as text
    spans: list[Span] = field(default_factory=list)


def _num(value: Any) -> float:
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else math.nan


def _get(obj: Any, path: str) -> Any:
    for key in path.split("."):
        if not isinstance(obj, dict):
            return None
        obj = obj.get(key)
    return obj


#: the stream settings whose changes are marked (stats.quality as server/stream/quality.py sends it; the bitrate, which
#: moves every second, is plotted as the target instead)
SETTING_KEYS = ("width", "height", "fps", "scale")


def _describe_stream(stream: Any) -> str:
    """``summary.stream`` as one line: "1280x480 @ 72 fps, scale 0.75, 2500 kbit/s, 3 changes (why), asked ..."."""
    if not isinstance(stream, dict) or not ("width" in stream and "height" in stream):
        return _describe_settings(stream)
    text = f"{stream['width']}x{stream['height']}"
    if _num(stream.get("fps")) > 0:
        text += f" @ {stream['fps']:g} fps"
    if math.isfinite(_num(stream.get("scale"))):
        text += f", scale {stream['scale']:g}"
    if math.isfinite(_num(stream.get("bitrate_kbps"))):
        text += f", {stream['bitrate_kbps']:g} kbit/s"
    if stream.get("foveated"):
        text += ", foveated"
    if isinstance(stream.get("changes"), int):
        text += f", {stream['changes']} change{'s' if stream['changes'] != 1 else ''}"
        if stream.get("reason"):
            text += f" (last: {stream['reason']})"
    asked = stream.get("asked")
    if isinstance(asked, dict) and asked.get("width"):
        text += f"; asked {asked.get('width')}x{asked.get('height')}"
        if _num(asked.get("fps")) > 0:
            text += f" @ {asked['fps']:g} fps"
    return text


def _describe_settings(value: Any) -> str:
    if isinstance(value, dict):
        return ", ".join(f"{k} {_describe_settings(v)}" for k, v in value.items())
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def timeline(run: Run) -> Timeline:
    """The run's time series (see :class:`Timeline`)."""
    s = run.summary
    frames = sorted(
        (f for f in run.frames if isinstance(f, dict) and math.isfinite(_num(f.get("shown_ms")))),
        key=lambda f: f["shown_ms"],
    )
    clock = s.get("clock") or {}
    t0 = _num(clock.get("client_start_ms"))
    if not math.isfinite(t0):
        t0 = frames[0]["shown_ms"] if frames else 0.0
    window = s.get("window_ms")
    end_ms = _num(window[1]) if isinstance(window, list) and len(window) == 2 else math.nan
    if not math.isfinite(end_ms):
        end_ms = frames[-1]["shown_ms"] if frames else t0 + 1000.0
    fps_nominal = _num(s.get("server_fps"))
    period = 1000.0 / fps_nominal if fps_nominal > 0 else 1000.0 / 30.0

    def col(key: str) -> np.ndarray:
        return np.array([_num(f.get(key)) for f in frames], dtype=float)

    shown = col("shown_ms")
    pose_t = col("pose_t_ms")
    enc = col("encoder_in_ms")
    t_s = (shown - t0) / 1000.0
    raw_angle = col("unpredicted_angle_error_deg")

    # gaps: between consecutive shown frames of the same session (a reconnect's gap shows as its span instead)
    sessions = np.array([f.get("session", 0) for f in frames])
    same = sessions[1:] == sessions[:-1] if len(frames) > 1 else np.zeros(0, dtype=bool)
    gap_ms = np.diff(shown)[same] if len(frames) > 1 else np.zeros(0)
    gap_t = t_s[1:][same] if len(frames) > 1 else np.zeros(0)

    span_s = max((end_ms - t0) / 1000.0, 0.0)
    edges = np.arange(0.0, math.ceil(span_s) + 1.0, 1.0)
    counts, _ = np.histogram(t_s, bins=edges) if edges.size > 1 else (np.zeros(0), None)
    fps_t = edges[:-1] + 0.5
    fps = counts.astype(float)
    if fps.size and span_s % 1.0 > 0:  # the last bin is partial
        fps[-1] = fps[-1] / (span_s % 1.0) if span_s % 1.0 > 0.05 else math.nan

    # stats: on the client clock via their own clock offset (client - server), else the nearest one known
    stats = [m for m in run.stats if isinstance(m, dict) and math.isfinite(_num(m.get("server_ms")))]
    offsets = [_num(m.get("clock_offset_ms")) for m in stats]
    known = [i for i, o in enumerate(offsets) if math.isfinite(o)]
    st_t, st_bitrate, st_fps, st_drops, st_target = [], [], [], [], []
    settings: list[tuple[float, dict[str, Any]]] = []
    prev_drops: tuple[float, float] | None = None
    for i, m in enumerate(stats):
        if not known:
            break
        off = offsets[i] if math.isfinite(offsets[i]) else offsets[min(known, key=lambda k: abs(k - i))]
        t = (m["server_ms"] + off - t0) / 1000.0
        st_t.append(t)
        st_bitrate.append(_num(m.get("bitrate_kbps")))
        st_fps.append(_num(m.get("fps")))
        dropped = _num(m.get("frames_dropped"))
        if prev_drops is not None and t > prev_drops[0] and dropped >= prev_drops[1]:
            st_drops.append((dropped - prev_drops[1]) / (t - prev_drops[0]))
        else:
            st_drops.append(math.nan)
        prev_drops = (t, dropped)
        quality = m.get("quality")
        st_target.append(_num(quality.get("bitrate_kbps")) if isinstance(quality, dict) else math.nan)
        if isinstance(quality, dict):
            picked = {k: quality[k] for k in SETTING_KEYS if k in quality}
            if picked and (not settings or settings[-1][1] != picked):
                settings.append((t, picked))

    spans = []
    for r in s.get("reconnects") or []:
        lost = _num(r.get("lost_ms"))
        if math.isfinite(lost):
            back = _num(r.get("back_ms"))
            spans.append(
                Span(
                    (lost - t0) / 1000.0,
                    (back - t0) / 1000.0 if math.isfinite(back) else None,
                    "reconnect",
                    f"reconnect ({r.get('reason') or 'lost'})",
                )
            )
    net = s.get("network")
    for item in net if isinstance(net, list) else [net] if isinstance(net, dict) else []:
        start = _num(item.get("from_ms")) if isinstance(item, dict) else math.nan
        if math.isfinite(start):
            end = _num(item.get("to_ms"))
            spans.append(
                Span(
                    (start - t0) / 1000.0,
                    (end - t0) / 1000.0 if math.isfinite(end) else None,
                    "network",
                    str(item.get("what") or item.get("label") or "network"),
                )
            )
    stream = s.get("stream")
    return Timeline(
        t0_ms=t0,
        end_s=span_s,
        warmup_s=_num(s.get("warmup_s")) if math.isfinite(_num(s.get("warmup_s"))) else 0.0,
        frame_period_ms=period,
        t_s=t_s,
        m2p_ms=col("m2p_ms"),
        pose_to_encoder_ms=enc - pose_t,
        encoder_to_shown_ms=shown - enc,
        lookahead_ms=col("lookahead_ms"),
        angle_deg=col("angle_error_deg"),
        position_m=col("position_error_m"),
        unpredicted_angle_deg=raw_angle,
        unpredicted_position_m=col("unpredicted_position_error_m"),
        has_unpredicted=bool(np.isfinite(raw_angle).any()),
        gap_t_s=np.asarray(gap_t, dtype=float),
        gap_ms=np.asarray(gap_ms, dtype=float),
        fps_t_s=fps_t,
        fps=fps,
        stats_t_s=np.array(st_t, dtype=float),
        bitrate_kbps=np.array(st_bitrate, dtype=float),
        server_fps=np.array(st_fps, dtype=float),
        drops_per_s=np.array(st_drops, dtype=float),
        target_kbps=np.array(st_target, dtype=float),
        settings=settings,
        settings_note=None if stream is None else _describe_stream(stream),
        spans=spans,
    )


# ------------------------------------------------------------------------------------------------------ table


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
        "tick, the render and the colour conversion) and encoder -> shown (encode, RTP, network, decode; the replay "
        "shows a frame when it is decoded, so it has no display wait). The line is the M2P; the grey band the "
        "warm-up, left out of the table.",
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
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def write_report(runs: Sequence[Run], out: Path, title: str | None = None) -> Path:
    """Write the report of ``runs`` (labelled here when they have no label) to ``out``; returns ``out``."""
    from server.headset import report_figures  # matplotlib: loaded only when a report is asked for

    if not runs:
        raise ReportError("no runs to report")
    label_runs(runs)
    timelines = [timeline(r) for r in runs]
    figures = report_figures.draw_all(runs, timelines)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(render_html(runs, figures, title), encoding="utf-8")
    return out
