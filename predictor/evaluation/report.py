"""What ``vvcast eval`` writes beyond results.csv and summary.csv: t-tests, figures and an HTML report.

:func:`write_all` always writes ``ttests.csv`` (Welch tests of each predictor against the baseline, see
:mod:`predictor.evaluation.ttest`); with ``figures=True`` it also writes the paper's figures as ``figures/*.png`` (see
:mod:`predictor.evaluation.figures`) and ``report.html``, one self-contained page (inline style, relative links to the
PNGs) with the protocol, the metric, every table and every figure.
"""

from __future__ import annotations

import html
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields, is_dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from predictor.evaluation.evaluate import summary_rows
from predictor.evaluation.metrics import RESULT_COLUMNS, SUMMARY_COLUMNS
from predictor.evaluation.ttest import BASELINE, TTestRow, significance_mark, ttests_against_baseline, write_ttests_csv

if TYPE_CHECKING:
    from predictor.evaluation.evaluate import EvalResult
    from predictor.evaluation.kinematics import Speeds

METRIC_NOTE = {
    "geodesic": (
        "Angular errors are geodesic: the true rotation angle between measured and predicted orientation, "
        "2&middot;acos(min(1, |&lang;q, q&#770;&rang;|)) after normalising both quaternions, in degrees. "
        "q and &minus;q are the same rotation and score 0."
    ),
    "paper": (
        "Angular errors use the paper's metric, as its published code computed it: the norm of the "
        "quaternion logarithm |log(q<sup>&minus;1</sup> q&#770;)| on the raw, unnormalised 4-vectors "
        "(pyquaternion's <code>Quaternion.distance</code>), in degrees. For unit quaternions close together "
        "this is <em>half</em> the rotation angle; it does not treat q and &minus;q as the same rotation, "
        "so a sign flip of the HoloLens quaternion scores about 180&deg;, and unnormalised predictions can "
        "score over 180&deg;. Use it to reproduce the paper's numbers, not to judge a predictor."
    ),
}
_METRIC_BOTH = (
    "Two angle metrics exist. <b>geodesic</b> (the default) scores the true rotation angle "
    "2&middot;acos|&lang;q, q&#770;&rang;| after normalising, treating q and &minus;q as the same rotation. "
    "<b>paper</b> reproduces the published code: the quaternion logarithm's norm on raw 4-vectors, which is "
    "half the rotation angle for small errors, scores a quaternion sign flip as about 180&deg; and has no "
    "sign handling. For the same prediction the geodesic angle is therefore about twice the paper's value, "
    "except around the HoloLens's sign flips, where the paper metric jumps to about 180&deg;: its maxima, "
    "99th percentiles and counts above 10&deg;/45&deg; measure sign flips more than prediction quality."
)


@dataclass(frozen=True)
class FigureSet:
    """The figure files written for one report, and the LAT (ms) the box plots show."""

    trace: Path
    speed_cdf: Path
    mean_speed: Path
    error_boxes: Path
    mae_vs_lat: Path
    box_lat_ms: int

    def paths(self) -> list[Path]:
        return [self.trace, self.speed_cdf, self.mean_speed, self.error_boxes, self.mae_vs_lat]


def choose_box_lat(lat_ms: Sequence[int], wanted_ms: int) -> int:
    """``wanted_ms`` when it was evaluated, else the nearest evaluated LAT (the lower one on a tie)."""
    if not lat_ms:
        raise ValueError("the evaluation has no look-ahead times")
    lats = sorted(int(x) for x in lat_ms)
    return min(lats, key=lambda x: (abs(x - wanted_ms), x))


def trace_speeds(traces: Mapping[str, object]) -> dict[str, Speeds]:
    """Savitzky-Golay smoothed speeds of each trace (``t_s``, ``position_m``, ``orientation_xyzw``)."""
    from predictor.evaluation.kinematics import speeds  # scipy.signal: only loaded when figures are asked for

    return {name: speeds(tr.t_s, tr.position_m, tr.orientation_xyzw) for name, tr in traces.items()}


def _angle_label(metric: str, what: str) -> str:
    return f"{what} (deg, {metric} metric)"


def write_figures(
    result: EvalResult, fig_dir: Path, box_lat_ms: int, speeds_by_trace: Mapping[str, Speeds]
) -> FigureSet:
    """Write the five figures of ``result`` into ``fig_dir``."""
    from predictor.evaluation import figures as fig  # matplotlib: only loaded when figures are asked for

    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    names = list(result.prepared)
    if not names:
        raise ValueError("the evaluation has no traces to plot")
    first = result.prepared[names[0]]
    lat = choose_box_lat(result.lat_ms, box_lat_ms)
    at_lat = {(e.method, e.trace): (e.pos_err_m, e.ang_err_deg) for e in result.errors if int(e.lat_ms) == lat}
    metric = str(result.metric)
    return FigureSet(
        trace=fig.plot_trace(names[0], first.t_s, first.position_m, first.orientation_xyzw, fig_dir / "fig1_trace.png"),
        speed_cdf=fig.plot_speed_cdfs(speeds_by_trace, fig_dir / "fig2_speed_cdf.png"),
        mean_speed=fig.plot_mean_speeds(speeds_by_trace, fig_dir / "fig3_mean_speed.png"),
        error_boxes=fig.plot_error_boxes(
            at_lat,
            list(result.methods),
            names,
            lat,
            fig_dir / f"fig4_error_boxes_lat{lat}ms.png",
            angle_label=_angle_label(metric, "angular error"),
        ),
        mae_vs_lat=fig.plot_mae_vs_lat(
            summary_rows(result),
            list(result.methods),
            fig_dir / "fig5_mae_vs_lat.png",
            angle_label=_angle_label(metric, "MAE angle"),
        ),
        box_lat_ms=lat,
    )


# ----------------------------------------------------------------------------------------------------- HTML


class _PValue(float):
    """A p-value for display: 0.0 (below the smallest double) shows as "< 1e-300"."""


def _fmt(value: object) -> str:
    if isinstance(value, _PValue) and float(value) == 0.0:
        return "&lt;&thinsp;1e-300"
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        v = float(value)
        if not np.isfinite(v):
            return "&ndash;" if np.isnan(v) else html.escape(str(v))
        return f"{v:.4g}"
    return html.escape(str(value))


def _table(table_id: str, columns: Sequence[str], rows: Iterable[Sequence[object]], numeric_from: int = 1) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    body = []
    for row in rows:
        cells = "".join(
            f'<td class="{"num" if i >= numeric_from else "txt"}">{_fmt(v)}</td>' for i, v in enumerate(row)
        )
        body.append(f"<tr>{cells}</tr>")
    return f'<table id="{table_id}"><thead><tr>{head}</tr></thead>\n<tbody>\n' + "\n".join(body) + "\n</tbody></table>"


def _describe(value: object) -> str:
    if is_dataclass(value) and not isinstance(value, type):
        return ", ".join(f"{f.name} = {getattr(value, f.name)}" for f in fields(value))
    if isinstance(value, Mapping):
        return ", ".join(f"{k} = {v}" for k, v in value.items())
    return str(value)


def _sampling_summary(traces: Mapping[str, object]) -> str:
    n = [len(tr.t_s) for tr in traces.values()]
    steps_ms = np.concatenate([np.diff(np.asarray(tr.t_s, dtype=float)) * 1e3 for tr in traces.values()])
    if steps_ms.size == 0:
        return f"{len(n)} traces"
    counts = f"{min(n)}" if min(n) == max(n) else f"{min(n)}&ndash;{max(n)}"
    return (
        f"{len(n)} traces, {counts} samples each, step median "
        f"{np.median(steps_ms):.3g} ms (min {steps_ms.min():.3g}, max {steps_ms.max():.3g} ms)"
    )


def _img(path: Path, out_dir: Path, alt: str) -> str:
    rel = path.relative_to(out_dir).as_posix()
    return (
        f'<figure><img src="{html.escape(rel)}" alt="{html.escape(alt)}">'
        f"<figcaption>{html.escape(alt)}</figcaption></figure>"
    )


_STYLE = """
body { font-family: sans-serif; margin: 2em auto; max-width: 1300px; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 2px 6px; }
th { background: #eee; position: sticky; top: 0; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
figure { margin: 1em 0; } img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #555; }
.note { background: #f6f6f0; border-left: 4px solid #cc9; padding: 0.5em 1em; }
details { margin-bottom: 1em; }
"""


def render_html(
    result: EvalResult,
    out_dir: Path,
    figure_set: FigureSet,
    ttest_rows: Sequence[TTestRow],
    speeds_by_trace: Mapping[str, Speeds],
    requested_box_lat_ms: int,
) -> str:
    """The report page for ``result`` (figures already written under ``out_dir``)."""
    from predictor.evaluation.kinematics import SG_POLYORDER, SG_WINDOW

    metric = str(result.metric)
    methods = list(result.methods)
    summary = summary_rows(result)
    extra = [c for c in ("n_scored", "n_skipped_gap") if summary and c in summary[0]]
    trained_on = getattr(result, "autoreg_trained_on", None)
    first_trace = next(iter(result.prepared))
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8"><title>vvcast evaluation report</title>',
        f"<style>{_STYLE}</style></head><body>",
        "<h1>vvcast head-motion prediction: evaluation report</h1>",
        "<h2>Setup</h2><ul>",
        f"<li>Protocol: <b>{html.escape(_describe(result.protocol))}</b></li>",
        f"<li>Evaluated traces: {_sampling_summary(result.prepared)}</li>",
        f"<li>Methods: {html.escape(', '.join(methods))}"
        + (f" (autoreg fitted on trace {html.escape(str(trained_on))})" if trained_on else "")
        + "</li>",
        f"<li>Look-ahead times (LAT): {html.escape(', '.join(str(x) for x in result.lat_ms))} ms</li>",
        f"<li>Angle metric: <b>{html.escape(metric)}</b></li></ul>",
        f'<p class="note">{METRIC_NOTE.get(metric, "")} {_METRIC_BOTH}</p>',
        "<h2>Mean over traces</h2>",
        "<p>Mean of the per-trace figures, per method and LAT (as in summary.csv).</p>",
        _table(
            "summary",
            ["method", "lat_ms", "n_traces", *SUMMARY_COLUMNS, *extra],
            ([r["method"], r["lat_ms"], r["n_traces"]] + [r[c] for c in (*SUMMARY_COLUMNS, *extra)] for r in summary),
        ),
        _img(figure_set.mae_vs_lat, out_dir, "Figure 5: MAE against look-ahead time per method, mean over traces"),
        "<h2>Errors per trace</h2>",
    ]
    box_note = (
        ""
        if figure_set.box_lat_ms == requested_box_lat_ms
        else (f" ({requested_box_lat_ms} ms was not evaluated; the nearest evaluated LAT is shown)")
    )
    parts.append(
        _img(
            figure_set.error_boxes,
            out_dir,
            f"Figure 4: errors per trace at LAT {figure_set.box_lat_ms} ms{box_note}; "
            "boxes: quartiles, whiskers: 1st and 99th percentiles, log scale",
        )
    )
    parts.append("<h2>Welch t-tests against the baseline</h2>")
    if BASELINE not in methods:
        parts.append(
            f'<p class="note" id="no-ttests">No t-tests: the method <code>{BASELINE}</code> was not '
            "evaluated, so there is nothing to test the predictors against (ttests.csv has its "
            f"header only). Add <code>--method {BASELINE}</code> to get them.</p>"
        )
    else:
        parts.append(
            "<p>Welch's two-sample t-test (unequal variances, "
            "<code>scipy.stats.ttest_ind(equal_var=False)</code>) of each method's errors against the "
            "baseline's, per trace, LAT and quantity (pos: position error in m; ang: angular error in deg). "
            "t &lt; 0: the method's mean error is lower. Marks: *** p &lt; 0.001, ** p &lt; 0.01, "
            "* p &lt; 0.05, n.s. otherwise. Successive errors of one run are strongly "
            "autocorrelated, which the test's independence assumption ignores, so these p-values overstate "
            "the evidence; read them as a ranking aid, not as exact error rates.</p>"
        )
        parts.append(
            _table(
                "ttests",
                [
                    "method",
                    "trace",
                    "lat_ms",
                    "quantity",
                    "mean_method",
                    "mean_baseline",
                    "t",
                    "p",
                    "sig.",
                    "n_method",
                    "n_baseline",
                ],
                (
                    [
                        r.method,
                        r.trace,
                        r.lat_ms,
                        r.quantity,
                        r.mean_method,
                        r.mean_baseline,
                        r.t,
                        _PValue(r.p),
                        significance_mark(r.p),
                        r.n_method,
                        r.n_baseline,
                    ]
                    for r in ttest_rows
                ),
                numeric_from=4,
            )
        )
    parts += [
        "<h2>Head motion</h2>",
        _img(
            figure_set.trace,
            out_dir,
            f"Figure 1: trace {first_trace}, position and Euler angles (yaw, pitch, roll; unwrapped) over time",
        ),
        f"<p>Speeds from Savitzky-Golay smoothed differences (window {SG_WINDOW} samples, order "
        f"{SG_POLYORDER}); angular speed is the rotation rate of the relative rotation between successive "
        "orientations.</p>",
        _img(figure_set.speed_cdf, out_dir, "Figure 2: CDFs of linear and angular speed"),
        _img(figure_set.mean_speed, out_dir, "Figure 3: mean speed per trace with the 95th percentile"),
        _table(
            "speeds",
            [
                "trace",
                "mean_linear_m_s",
                "p95_linear_m_s",
                "max_linear_m_s",
                "mean_angular_deg_s",
                "p95_angular_deg_s",
                "max_angular_deg_s",
            ],
            (
                [
                    name,
                    s.linear_m_s.mean(),
                    np.percentile(s.linear_m_s, 95),
                    s.linear_m_s.max(),
                    s.angular_deg_s.mean(),
                    np.percentile(s.angular_deg_s, 95),
                    s.angular_deg_s.max(),
                ]
                for name, s in speeds_by_trace.items()
            ),
        ),
        "<h2>All results</h2><p>One row per method, trace and LAT (as in results.csv).</p>",
        _table("results", RESULT_COLUMNS, ([r[c] for c in RESULT_COLUMNS] for r in result.rows), numeric_from=2),
        "</body></html>",
    ]
    return "\n".join(parts) + "\n"


def write_all(result: EvalResult, out_dir: Path, figures: bool, box_lat_ms: int = 60) -> list[Path]:
    """Write ttests.csv, and with ``figures`` also figures/*.png and report.html, into ``out_dir``.

    Returns the paths written. The t-tests need a ``baseline`` run; without one ttests.csv has only its header
    and the report says why. The box plots show ``box_lat_ms`` (ms), or the nearest evaluated LAT.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = ttests_against_baseline(result.errors) if BASELINE in result.methods else []
    written = [write_ttests_csv(rows, out_dir / "ttests.csv")]
    if not figures:
        return written
    speeds_by_trace = trace_speeds(result.prepared)
    figure_set = write_figures(result, out_dir / "figures", box_lat_ms, speeds_by_trace)
    written += figure_set.paths()
    report = out_dir / "report.html"
    report.write_text(render_html(result, out_dir, figure_set, rows, speeds_by_trace, box_lat_ms), encoding="utf-8")
    written.append(report)
    return written
