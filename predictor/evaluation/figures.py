"""The paper's evaluation figures as PNG files (matplotlib, Agg canvas, no pyplot state).

Figures, numbered as :func:`predictor.evaluation.report.write_all` writes them:

1. one trace's position (x, y, z in m) and Euler angles (yaw, pitch, roll in deg, unwrapped) over time;
2. CDFs of linear speed (m/s) and angular speed (deg/s), one thin line per trace and the pooled CDF;
3. mean linear and angular speed per trace, with the 95th percentile marked;
4. per-trace box plots of position and angular errors at one look-ahead time (LAT), one box per method per
   trace, whiskers at the 1st and 99th percentiles, log y axis;
5. mean absolute error (MAE) against LAT per method, mean over traces, for position and angle.

Each function draws on its own :class:`matplotlib.figure.Figure` (never the global pyplot figure manager),
so figures can be made from any thread. Long series are thinned before plotting (a fixed number of points
per line, flier markers capped per box) so that all figures for 3 methods x 10 traces take a few seconds.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib import cbook
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from predictor.evaluation.kinematics import Speeds, euler_angles_deg

#: at most this many points per plotted time series or CDF
MAX_LINE_POINTS = 2000
#: at most this many flier markers per box (the most extreme kept, the rest thinned evenly)
MAX_FLIERS_PER_BOX = 60
#: the speed CDFs' x axis ends a little above this percentile of all speeds
CDF_AXIS_PERCENTILE = 99.9
DPI = 100
_COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f"]
_MARKERS = ["s", "o", "H", "^", "D", "v", "P", "X"]


def method_colour(index: int) -> str:
    return _COLOURS[index % len(_COLOURS)]


def _stride(n: int, max_points: int = MAX_LINE_POINTS) -> int:
    return max(1, -(-n // max_points))


def _grid(ax: Axes) -> None:
    ax.grid(True, which="major", linestyle="dotted", linewidth=1)


def _save(fig: Figure, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, facecolor="white")
    return path


def plot_trace(name: str, t_s: np.ndarray, position_m: np.ndarray, orientation_xyzw: np.ndarray, path: Path) -> Path:
    """Figure 1: position (m) and yaw/pitch/roll (deg, unwrapped) of one trace over time (s)."""
    t_s = np.asarray(t_s, dtype=float)
    t_rel_s = t_s - t_s[0]
    position_m = np.asarray(position_m, dtype=float)
    angles_deg = euler_angles_deg(orientation_xyzw)  # unwrap on the full series, then thin
    k = _stride(t_s.size)
    fig = Figure(figsize=(12, 6), layout="constrained")
    ax_pos, ax_ang = fig.subplots(2, 1, sharex=True)
    for i, (label, style) in enumerate(zip("xyz", ["-", "--", "-."], strict=True)):
        ax_pos.plot(t_rel_s[::k], position_m[::k, i], style, label=label, color=method_colour(i))
    for i, (label, style) in enumerate(zip(["yaw", "pitch", "roll"], ["-", "--", "-."], strict=True)):
        ax_ang.plot(t_rel_s[::k], angles_deg[::k, i], style, label=label, color=method_colour(i))
    ax_pos.set_ylabel("position (m)")
    ax_ang.set_ylabel("angle (deg)")
    ax_ang.set_xlabel("time (s)")
    ax_pos.set_xlim(0.0, float(t_rel_s[-1]))
    for ax in (ax_pos, ax_ang):
        ax.legend(loc="upper left")
        _grid(ax)
    fig.suptitle(f"Trace {name}: position and orientation")
    return _save(fig, path)


def _cdf_points(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, F) of the empirical CDF at MAX_LINE_POINTS quantile levels."""
    levels = np.linspace(0.0, 1.0, min(MAX_LINE_POINTS, max(values.size, 2)))
    return np.quantile(values, levels), levels


def plot_speed_cdfs(speeds_by_trace: Mapping[str, Speeds], path: Path) -> Path:
    """Figure 2: CDFs of linear (m/s) and angular (deg/s) speed, per trace (thin) and pooled (thick)."""
    fig = Figure(figsize=(10, 4.5), layout="constrained")
    ax_lin, ax_ang = fig.subplots(1, 2, sharey=True)
    for ax, attr, unit in (
        (ax_lin, "linear_m_s", "linear speed (m/s)"),
        (ax_ang, "angular_deg_s", "angular speed (deg/s)"),
    ):
        names = list(speeds_by_trace)
        series = [np.asarray(getattr(speeds_by_trace[n], attr)) for n in names]
        for values in series:
            x, f = _cdf_points(values)
            ax.plot(x, f, color="#7f7f7f", linewidth=0.8, alpha=0.6)
        pooled = np.concatenate(series)
        x, f = _cdf_points(pooled)
        ax.plot(x, f, color="black", linewidth=2.0, label=f"all {len(series)} traces")
        ax.plot([], [], color="#7f7f7f", linewidth=0.8, label="one trace")
        # a tracking glitch (a position jump) can reach tens of m/s: cut the axis, say where the maximum is
        top = float(np.percentile(pooled, CDF_AXIS_PERCENTILE)) * 1.15
        peak = float(np.max(pooled))
        if peak > top > 0:
            peak_trace = names[int(np.argmax([np.max(v) for v in series]))]
            ax.set_xlabel(f"{unit}; axis cut at {CDF_AXIS_PERCENTILE:g}th pct, max {peak:.3g} (trace {peak_trace})")
        else:
            top = peak if peak > 0 else 1.0
            ax.set_xlabel(unit)
        ax.set_xlim(0.0, top)
        ax.set_ylim(0.0, 1.0)
        ax.legend(loc="lower right")
        _grid(ax)
    ax_lin.set_ylabel("CDF")
    fig.suptitle("Head speed (Savitzky-Golay smoothed)")
    return _save(fig, path)


def plot_mean_speeds(speeds_by_trace: Mapping[str, Speeds], path: Path) -> Path:
    """Figure 3: mean linear and angular speed per trace (bars) with the 95th percentile (markers)."""
    names = list(speeds_by_trace)
    x = np.arange(len(names))
    fig = Figure(figsize=(max(8.0, 0.6 * len(names) + 4.0), 4.5), layout="constrained")
    ax_lin, ax_ang = fig.subplots(1, 2)
    for ax, attr, unit, colour in (
        (ax_lin, "linear_m_s", "m/s", _COLOURS[0]),
        (ax_ang, "angular_deg_s", "deg/s", _COLOURS[1]),
    ):
        values = [np.asarray(getattr(speeds_by_trace[n], attr)) for n in names]
        means = np.array([v.mean() for v in values])
        p95 = np.array([np.percentile(v, 95) for v in values])
        ax.bar(x, means, width=0.6, color=colour, label="mean")
        ax.plot(
            x,
            p95,
            linestyle="none",
            marker="_",
            markersize=18,
            markeredgewidth=2.5,
            color="black",
            label="95th percentile",
        )
        ax.vlines(x, means, p95, color="black", linewidth=0.8, alpha=0.5)
        ax.set_xticks(x, names)
        ax.set_xlabel("trace")
        ax.set_ylabel(f"speed ({unit})")
        ax.set_ylim(0.0, float(p95.max()) * 1.3 if p95.size and p95.max() > 0 else 1.0)
        ax.legend(loc="upper left", ncols=2)
        _grid(ax)
    ax_lin.set_title("linear speed")
    ax_ang.set_title("angular speed")
    return _save(fig, path)


def _box_stats(values: np.ndarray, label: str) -> dict:
    """matplotlib box statistics with 1%/99% whiskers and at most MAX_FLIERS_PER_BOX fliers."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if values.size == 0:
        values = np.array([np.nan])
    stats = cbook.boxplot_stats(values, whis=(1, 99), labels=[label])[0]
    fliers = np.sort(np.asarray(stats["fliers"], dtype=float))
    if fliers.size > MAX_FLIERS_PER_BOX:
        keep = np.unique(np.linspace(0, fliers.size - 1, MAX_FLIERS_PER_BOX).round().astype(int))
        fliers = fliers[keep]  # includes both extremes
    stats["fliers"] = fliers
    return stats


def _log_limits(stats: Sequence[dict]) -> tuple[float, float] | None:
    """Log-axis limits from the lowest positive 1% whisker (/5) to the largest value (x2), or None.

    Errors far below the 1st percentile (numerically zero, 1e-16 m) would otherwise squash the boxes; those
    fliers fall below the axis.
    """
    lows = [float(s["whislo"]) for s in stats if np.isfinite(s["whislo"]) and s["whislo"] > 0]
    lows += [float(s["q1"]) for s in stats if np.isfinite(s["q1"]) and s["q1"] > 0]
    highs = [float(s["whishi"]) for s in stats if np.isfinite(s["whishi"]) and s["whishi"] > 0]
    highs += [float(np.max(s["fliers"])) for s in stats if np.size(s["fliers"]) and np.max(s["fliers"]) > 0]
    if not lows or not highs:
        return None
    return min(lows) / 5.0, max(highs) * 2.0


def plot_error_boxes(
    errors: Mapping[tuple[str, str], tuple[np.ndarray, np.ndarray]],
    methods: Sequence[str],
    traces: Sequence[str],
    lat_ms: int,
    path: Path,
    angle_label: str = "angular error (deg)",
) -> Path:
    """Figure 4: box plots of position (m) and angular (deg) errors per trace, one box per method, at one LAT.

    ``errors[(method, trace)] = (pos_err_m, ang_err_deg)``. Whiskers at the 1st and 99th percentiles; log y
    axis from a fifth of the lowest 1% whisker: errors below it (numerically zero) are not drawn.
    """
    n_m = len(methods)
    width = 0.8 / max(n_m, 1)
    fig = Figure(figsize=(max(10.0, 0.35 * n_m * len(traces) + 3.0), 7.5), layout="constrained")
    ax_pos, ax_ang = fig.subplots(2, 1, sharex=True)
    flierprops = {"marker": "o", "markersize": 2.5, "markeredgecolor": "#686868", "alpha": 0.6}
    all_pos: list[dict] = []
    all_ang: list[dict] = []
    for j, method in enumerate(methods):
        pos_stats, ang_stats, positions = [], [], []
        for i, trace in enumerate(traces):
            if (method, trace) not in errors:
                continue
            pos, ang = errors[(method, trace)]
            pos_stats.append(_box_stats(pos, trace))
            ang_stats.append(_box_stats(ang, trace))
            positions.append(i - 0.4 + width * (j + 0.5))
        all_pos += pos_stats
        all_ang += ang_stats
        colour = method_colour(j)
        for ax, stats in ((ax_pos, pos_stats), (ax_ang, ang_stats)):
            if not stats:
                continue
            ax.bxp(
                stats,
                positions=positions,
                widths=width * 0.85,
                patch_artist=True,
                flierprops=flierprops,
                boxprops={"facecolor": colour, "alpha": 0.8},
                medianprops={"color": "black"},
                manage_ticks=False,
            )
    for ax, stats in ((ax_pos, all_pos), (ax_ang, all_ang)):
        ax.set_yscale("log", nonpositive="clip")
        limits = _log_limits(stats)
        if limits is not None:
            ax.set_ylim(*limits)
        _grid(ax)
    ax_pos.set_ylabel("position error (m)")
    ax_ang.set_ylabel(angle_label)
    ax_ang.set_xticks(np.arange(len(traces)), list(traces))
    ax_ang.set_xlim(-0.6, len(traces) - 0.4)
    ax_ang.set_xlabel("trace")
    ax_pos.legend(
        handles=[Patch(facecolor=method_colour(j), label=m) for j, m in enumerate(methods)],
        loc="upper left",
        ncols=max(1, n_m),
    )
    fig.suptitle(f"Errors per trace at LAT {lat_ms} ms (whiskers: 1st and 99th percentiles)")
    return _save(fig, path)


def plot_mae_vs_lat(
    summary: Sequence[Mapping[str, object]],
    methods: Sequence[str],
    path: Path,
    angle_label: str = "MAE angle (deg)",
) -> Path:
    """Figure 5: MAE of position (m) and angle (deg) against LAT (ms) per method, mean over traces.

    ``summary`` rows carry ``method``, ``lat_ms``, ``mae_pos_m``, ``mae_ang_deg``.
    """
    fig = Figure(figsize=(12, 4.8), layout="constrained")
    ax_pos, ax_ang = fig.subplots(1, 2)
    all_lats: set[int] = set()
    for j, method in enumerate(methods):
        rows = sorted((r for r in summary if r["method"] == method), key=lambda r: int(r["lat_ms"]))
        if not rows:
            continue
        lats = np.array([int(r["lat_ms"]) for r in rows])
        all_lats.update(lats.tolist())
        for ax, key in ((ax_pos, "mae_pos_m"), (ax_ang, "mae_ang_deg")):
            ax.plot(
                lats,
                [float(r[key]) for r in rows],
                marker=_MARKERS[j % len(_MARKERS)],
                color=method_colour(j),
                label=method,
            )
    ticks = sorted(all_lats)
    for ax in (ax_pos, ax_ang):
        ax.set_xlabel("look-ahead time (ms)")
        if ticks:
            ax.set_xticks(ticks)
        ax.set_ylim(bottom=0.0)
        ax.legend(loc="upper left")
        _grid(ax)
    ax_pos.set_ylabel("MAE position (m)")
    ax_ang.set_ylabel(angle_label)
    fig.suptitle("Mean absolute error against look-ahead time (mean over traces)")
    return _save(fig, path)
