"""The replay report's figures (headset.report): matplotlib on its own Agg figures (no pyplot state), one
column per run with shared axes, so that runs side by side compare at a glance. Each function returns PNG bytes.
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from headset.report.runs import GAP_FRAME_PERIODS, Run, Timeline

DPI = 72
COLUMN_W_IN = 6.4
#: the stages of M2P, in stacking order, and their colours
STAGE_COLOURS = {"pose -> encoder": "#4c72b0", "encoder -> shown": "#dd8452"}
ERROR_COLOUR = "#c44e52"
RAW_COLOUR = "#999999"
LOOKAHEAD_COLOUR = "#55a868"


def _figure(n_runs: int, rows: int, row_h_in: float = 2.4) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=(max(7.0, COLUMN_W_IN * n_runs), 0.6 + row_h_in * rows), layout="constrained")
    axes = np.asarray(fig.subplots(rows, n_runs, sharex="col", sharey="row", squeeze=False))
    return fig, axes


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, facecolor="white")
    return buf.getvalue()


def _decorate(ax: Axes, tl: Timeline, label_spans: bool = False) -> None:
    """Grid, the warm-up band, reconnects and network conditions as shaded spans, the run's time range."""
    ax.grid(True, linestyle="dotted", linewidth=0.8)
    end = max(tl.end_s, 0.1)
    if tl.warmup_s > 0:
        ax.axvspan(0.0, min(tl.warmup_s, end), color="#000000", alpha=0.06, linewidth=0)
    for span in tl.spans:
        colour = "#d62728" if span.kind == "reconnect" else "#ff7f0e"
        stop = span.end_s if span.end_s is not None else end
        ax.axvspan(span.start_s, max(stop, span.start_s + 0.02), color=colour, alpha=0.18, linewidth=0)
        if label_spans:
            ax.annotate(
                span.label,
                (span.start_s, 1.0),
                xycoords=("data", "axes fraction"),
                xytext=(2, -2),
                textcoords="offset points",
                va="top",
                fontsize=8,
                color=colour,
            )
    ax.set_xlim(0.0, end)


def _ylim_after_warmup(ax: Axes, tl: Timeline, *arrays: np.ndarray, scale: float = 1.0) -> None:
    """From 0 to a little above the largest value in the measured window (a warm-up spike does not flatten the rest)."""
    after = (tl.t_s >= tl.warmup_s) & (tl.t_s <= tl.end_s)  # the measured window
    tops = [float(np.nanmax(a[after])) for a in arrays if np.isfinite(a[after]).any()]
    _want_ylim(ax, 0.0, 1.1 * max(tops) * scale if tops and max(tops) > 0 else None)


def _want_ylim(ax: Axes, bottom: float | None = 0.0, top: float | None = None) -> None:
    """The y range this column asks for (None: from its data); _columns gives each row the union of its columns'
    (the row's axes are shared, and a set_ylim on one before the others have drawn would fix them all)."""
    ax.vvcast_ylim = (bottom, top)  # type: ignore[attr-defined]


def _note(ax: Axes, text: str) -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", fontsize=10, color="#777", wrap=True)


def _finite(*arrays: np.ndarray) -> np.ndarray:
    mask = np.ones(arrays[0].shape, dtype=bool)
    for a in arrays:
        mask &= np.isfinite(a)
    return mask


def _columns(
    runs: Sequence[Run], timelines: Sequence[Timeline], rows: int, draw: Callable[..., None], row_h_in: float = 2.4
) -> bytes:
    fig, axes = _figure(len(runs), rows, row_h_in)
    for j, (run, tl) in enumerate(zip(runs, timelines, strict=True)):
        draw(axes[:, j], tl, first_column=j == 0)
        axes[0, j].set_title(run.label, fontsize=11)
        axes[-1, j].set_xlabel("time since the first pose (s)")
    for row in axes:  # each row's axes are shared: the union of what its columns asked for, else of their data
        for ax in row:
            ax.relim()
            ax.autoscale_view(scalex=False)
        auto = [ax.get_ylim() for ax in row]
        wants = [getattr(ax, "vvcast_ylim", (None, None)) for ax in row]
        bottoms = [w[0] for w in wants if w[0] is not None]
        tops = [w[1] for w in wants if w[1] is not None]
        row[0].set_ylim(min(bottoms) if bottoms else min(a[0] for a in auto), max(tops or [a[1] for a in auto]))
    return _png(fig)


def plot_m2p_stages(runs: Sequence[Run], timelines: Sequence[Timeline]) -> bytes:
    def draw(axes: np.ndarray, tl: Timeline, first_column: bool) -> None:
        ax = axes[0]
        _decorate(ax, tl, label_spans=True)
        split = _finite(tl.pose_to_encoder_ms, tl.encoder_to_shown_ms)
        if split.any():
            ax.stackplot(
                tl.t_s[split],
                tl.pose_to_encoder_ms[split],
                tl.encoder_to_shown_ms[split],
                labels=list(STAGE_COLOURS),
                colors=list(STAGE_COLOURS.values()),
                alpha=0.75,
                linewidth=0,
            )
        m = np.isfinite(tl.m2p_ms)
        if m.any():
            ax.plot(tl.t_s[m], tl.m2p_ms[m], color="black", linewidth=0.6, label="M2P")
        else:
            _note(ax, "no frame with M2P in this run")
        if not split.any() and m.any():
            _note(ax, "no M2P split (no clock offset from the server's stats)")
        if first_column:
            ax.set_ylabel("ms")
        _ylim_after_warmup(ax, tl, tl.m2p_ms)
        if m.any():
            ax.legend(loc="upper right", fontsize=8)

    return _columns(runs, timelines, 1, draw, row_h_in=3.2)


def plot_lookahead(runs: Sequence[Run], timelines: Sequence[Timeline]) -> bytes:
    def draw(axes: np.ndarray, tl: Timeline, first_column: bool) -> None:
        ax = axes[0]
        _decorate(ax, tl, label_spans=True)
        m = np.isfinite(tl.m2p_ms)
        la = np.isfinite(tl.lookahead_ms)
        if m.any():
            ax.plot(tl.t_s[m], tl.m2p_ms[m], color="black", linewidth=0.6, label="measured M2P")
        if la.any():
            ax.plot(tl.t_s[la], tl.lookahead_ms[la], color=LOOKAHEAD_COLOUR, linewidth=1.2, label="look-ahead")
        if not (m.any() or la.any()):
            _note(ax, "no frame metadata in this run")
        else:
            ax.legend(loc="upper right", fontsize=8)
        if first_column:
            ax.set_ylabel("ms")
        _ylim_after_warmup(ax, tl, tl.m2p_ms, tl.lookahead_ms)

    return _columns(runs, timelines, 1, draw, row_h_in=3.0)


def plot_registration(runs: Sequence[Run], timelines: Sequence[Timeline]) -> bytes:
    def draw(axes: np.ndarray, tl: Timeline, first_column: bool) -> None:
        for ax, values, raw, unit, scale in (
            (axes[0], tl.angle_deg, tl.unpredicted_angle_deg, "angle (deg)", 1.0),
            (axes[1], tl.position_m, tl.unpredicted_position_m, "position (mm)", 1000.0),
        ):
            _decorate(ax, tl, label_spans=ax is axes[0])
            r = np.isfinite(raw)
            if r.any():
                ax.plot(tl.t_s[r], raw[r] * scale, color=RAW_COLOUR, linewidth=0.8, label="without prediction")
            v = np.isfinite(values)
            if v.any():
                ax.plot(tl.t_s[v], values[v] * scale, color=ERROR_COLOUR, linewidth=0.9, label="registration error")
                ax.legend(loc="upper right", fontsize=8)
            else:
                _note(ax, "no registration error in this run")
            if not tl.has_unpredicted and v.any():
                ax.text(
                    0.01,
                    0.97,
                    "no-prediction error not in this JSON (written by an older vvcast replay)",
                    transform=ax.transAxes,
                    va="top",
                    fontsize=8,
                    color="#777",
                )
            if first_column:
                ax.set_ylabel(unit)
            _ylim_after_warmup(ax, tl, values, raw, scale=scale)

    return _columns(runs, timelines, 2, draw)


def plot_gaps(runs: Sequence[Run], timelines: Sequence[Timeline]) -> bytes:
    def draw(axes: np.ndarray, tl: Timeline, first_column: bool) -> None:
        ax = axes[0]
        _decorate(ax, tl, label_spans=True)
        limit = GAP_FRAME_PERIODS * tl.frame_period_ms
        if tl.gap_ms.size:
            gaps = np.maximum(tl.gap_ms, 0.1)
            ax.plot(tl.gap_t_s, gaps, ".", markersize=2.5, color="#4c72b0", label="gap to the previous frame")
            big = gaps > limit
            if big.any():
                ax.vlines(
                    tl.gap_t_s[big],
                    0.1,
                    gaps[big],
                    color="#d62728",
                    linewidth=1.2,
                    label=f"> {GAP_FRAME_PERIODS:g} frame periods ({int(big.sum())})",
                )
            ax.set_yscale("log")
            _want_ylim(ax, max(0.5, float(np.nanmin(gaps)) * 0.8), max(limit * 2, float(np.nanmax(gaps)) * 1.5))
            ax.axhline(tl.frame_period_ms, color="#555", linewidth=0.8, linestyle="--", label="frame period")
            ax.legend(loc="upper right", fontsize=8)
        else:
            _note(ax, "fewer than two shown frames")
        if first_column:
            ax.set_ylabel("gap (ms)")
        ax = axes[1]
        _decorate(ax, tl)
        if tl.fps.size:
            ax.step(tl.fps_t_s, tl.fps, where="mid", color="black", linewidth=1.0, label="shown")
        st = np.isfinite(tl.server_fps)
        if st.any():
            ax.plot(tl.stats_t_s[st], tl.server_fps[st], color="#55a868", linewidth=1.0, label="sent (server)")
        dr = np.isfinite(tl.drops_per_s) & (tl.drops_per_s > 0)
        if dr.any():
            ax.bar(
                tl.stats_t_s[dr],
                tl.drops_per_s[dr],
                width=0.3,
                color="#d62728",
                alpha=0.7,
                label="dropped by the server",
            )
        _want_ylim(ax, 0.0, max(1.2 * 1000.0 / tl.frame_period_ms, 1.0))
        if first_column:
            ax.set_ylabel("frames per second")
        ax.legend(loc="lower right", fontsize=8)

    return _columns(runs, timelines, 2, draw)


def _settings_series(settings: list[tuple[float, dict[str, Any]]]) -> dict[str, tuple[list[float], list[float]]]:
    series: dict[str, tuple[list[float], list[float]]] = {}
    for t, values in settings:
        for key, value in values.items():
            if isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value):
                ts, vs = series.setdefault(key, ([], []))
                ts.append(t)
                vs.append(float(value))
    return series


def plot_bitrate(runs: Sequence[Run], timelines: Sequence[Timeline]) -> bytes:
    def draw(axes: np.ndarray, tl: Timeline, first_column: bool) -> None:
        ax = axes[0]
        _decorate(ax, tl, label_spans=True)
        b = np.isfinite(tl.bitrate_kbps)
        if b.any():
            ax.plot(
                tl.stats_t_s[b],
                tl.bitrate_kbps[b],
                color="#8172b3",
                marker=".",
                linewidth=1.2,
                label="sent (server stats)",
            )
            target = np.isfinite(tl.target_kbps) if tl.target_kbps.size == tl.stats_t_s.size else np.zeros(0, bool)
            if target.any():
                ax.step(
                    tl.stats_t_s[target],
                    tl.target_kbps[target],
                    where="post",
                    color="#c44e52",
                    linewidth=1.0,
                    linestyle="--",
                    label="target (quality controller)",
                )
            ax.legend(loc="upper right", fontsize=8)
        else:
            _note(ax, "no bitrate in the server's stats")
        for t, _ in tl.settings[1:]:
            ax.axvline(t, color="#555", linewidth=0.8, linestyle="--")
        _want_ylim(ax)
        if first_column:
            ax.set_ylabel("kbit/s")
        ax = axes[1]
        _decorate(ax, tl)
        series = _settings_series(tl.settings)
        if series:
            for i, (key, (ts, vs)) in enumerate(series.items()):
                first = vs[0] if vs[0] else 1.0
                ax.step(
                    [*ts, tl.end_s],
                    [v / first for v in [*vs, vs[-1]]],
                    where="post",
                    linewidth=1.2,
                    label=f"{key} (from {vs[0]:g})",
                    color=f"C{i}",
                )
            for t, values in tl.settings[1:]:
                ax.axvline(t, color="#555", linewidth=0.8, linestyle="--")
                ax.annotate(
                    ", ".join(f"{k} {v}" for k, v in values.items()),
                    (t, 0.02),
                    xycoords=("data", "axes fraction"),
                    rotation=90,
                    fontsize=7,
                    va="bottom",
                    ha="right",
                )
            ax.legend(loc="upper right", fontsize=8)
            rel = [v / (vs[0] or 1.0) for ts, vs in series.values() for v in vs]
            _want_ylim(ax, 0.0, 1.25 * max(rel))
            if first_column:
                ax.set_ylabel("setting / first value")
        else:
            text = "no stream settings from the server in this run (its stats carry no 'quality')"
            if tl.settings_note:
                text = f"stream settings (whole run): {tl.settings_note}"
            _note(ax, text)

    return _columns(runs, timelines, 2, draw)


#: figure id (report.FIGURES) -> its drawing function
DRAW: dict[str, Callable[[Sequence[Run], Sequence[Timeline]], bytes]] = {
    "m2p_stages": plot_m2p_stages,
    "lookahead": plot_lookahead,
    "registration": plot_registration,
    "gaps": plot_gaps,
    "bitrate": plot_bitrate,
}


def draw_all(runs: Sequence[Run], timelines: Sequence[Timeline]) -> dict[str, bytes]:
    """Every figure of the report as PNG bytes, by figure id."""
    return {name: draw(runs, timelines) for name, draw in DRAW.items()}
