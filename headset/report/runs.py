"""The runs a replay report shows: what ``vvcast replay --json`` wrote, read back (:func:`load_run`), and turned into
time series on one axis, seconds since the replay's first pose (:func:`timeline`): per shown frame M2P and its
stages, look-ahead, registration error and the error without prediction; the gaps between shown frames; the
server's ``stats`` and the events (reconnects, network conditions). :mod:`headset.report.figures` draws
them and :mod:`headset.report` lays out the page."""

from __future__ import annotations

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
