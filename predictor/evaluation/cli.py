"""``vvcast eval``: evaluate predictors offline on recorded traces and write the results (docs/evaluation.md).

Writes ``OUT/results.csv`` (one row per method, trace and look-ahead time), ``OUT/summary.csv`` (the mean over
traces per method and LAT), ``OUT/online_skipped.csv`` (online protocol: targets skipped in gaps), then, through
predictor.evaluation.report, ``OUT/ttests.csv`` and unless ``--no-figures`` the figures and ``OUT/report.html``.
A bad trace file ends the command with one line ``vvcast eval: error: FILE:LINE: what was expected`` and exit status 2.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

# Small matrices on a shared 2-core machine: OpenBLAS's thread pool only adds contention. Set before numpy loads.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

DEFAULT_METHODS = ["baseline", "kalman-paper", "autoreg"]
DEFAULT_LATS = [20, 40, 60, 80, 100]
PROG = "vvcast eval"


def configure(parser: argparse.ArgumentParser) -> None:
    from predictor.traces.options import add_trace_format_arguments

    parser.add_argument(
        "traces",
        nargs="+",
        metavar="TRACE_OR_DIR",
        help="trace files, or directories of *.csv trace files (or of scene folders of them: EyeNavGS)",
    )
    parser.add_argument(
        "--predictor",
        dest="method",
        nargs="+",
        default=DEFAULT_METHODS,
        metavar="NAME",
        help="predictors to evaluate (baseline kalman-paper autoreg cv kalman; default: %(default)s)",
    )
    # the old names, kept for one release (docs/evaluation.md): the same options as serve's and replay's now
    parser.add_argument(
        "--method",
        dest="method",
        nargs="+",
        action=_Renamed,
        new="--predictor",
        default=argparse.SUPPRESS,
        help=argparse.SUPPRESS,
    )
    parser.add_argument(
        "--lat-ms",
        dest="lat",
        nargs="+",
        type=_number(int, 0, above=True),
        default=DEFAULT_LATS,
        metavar="MS",
        help="look-ahead times in ms (default: %(default)s)",
    )
    parser.add_argument(
        "--lat",
        dest="lat",
        nargs="+",
        action=_Renamed,
        new="--lat-ms",
        type=_number(int, 0, above=True),
        default=argparse.SUPPRESS,
        help=argparse.SUPPRESS,
    )
    parser.add_argument(
        "--metric",
        choices=["geodesic", "paper"],
        default="geodesic",
        help="angle metric: the true rotation angle (default) or what the paper's code scored",
    )
    parser.add_argument(
        "--protocol",
        choices=["resampled", "online"],
        default="resampled",
        help="resampled: the paper's (5 ms grid); online: raw samples one by one, as a live server sees them",
    )
    parser.add_argument(
        "--step-ms", type=_number(float, 0, above=True), default=5.0, help="resampling step in ms (default 5)"
    )
    parser.add_argument("--samples", type=_number(int, 2), default=12001, help="samples kept after resampling (12001)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    parser.add_argument("--no-figures", action="store_true", help="skip the figures and report.html")
    parser.add_argument(
        "--box-lat", type=_number(int, 0, above=True), default=60, metavar="MS", help="LAT of the box plots (60)"
    )
    parser.add_argument(
        "--autoreg-train",
        default=None,
        metavar="TRACE",
        help="autoreg's training trace: a trace name among the inputs or a file (default: '3', the paper's)",
    )
    parser.add_argument(
        "--gap-ms",
        type=_number(float, 0, above=True),
        default=100.0,
        help="online protocol: skip targets in gaps longer than this",
    )
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress bar or summary table")
    add_trace_format_arguments(parser)


class _Renamed(argparse.Action):
    """An option's old name, kept for one release: it works as ``new`` does and says so on stderr."""

    def __init__(self, *args: Any, new: str, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.new = new

    def __call__(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option: Any = None
    ) -> None:
        setattr(namespace, self.dest, values)
        print(f"{PROG}: warning: {option} is now {self.new} (the old name goes in the next release)", file=sys.stderr)


def _number(kind: type[int] | type[float], minimum: float, *, above: bool = False) -> Callable[[str], int | float]:
    """An argparse ``type=``: a finite ``kind`` at least (with ``above``: more than) ``minimum``. The same rule as
    server/cli_common.py's ``number``, which predictor/ may not import."""

    def parse(text: str) -> int | float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be {'an integer' if kind is int else 'a number'}, got {text!r}"
            ) from None
        if not math.isfinite(value) or (value <= minimum if above else value < minimum):
            raise argparse.ArgumentTypeError(f"must be {'>' if above else '>='} {minimum:g}, got {text!r}")
        return value

    return parse


def _unwritable_dir(out: Path) -> str | None:
    """Why ``out`` cannot be the output directory (it, or the nearest folder above it that exists, is not a
    writable directory), or None; nothing is created."""
    probe = out
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        return "exists and is not a directory" if probe == out else f"{probe} is not a directory"
    if not os.access(probe, os.W_OK | os.X_OK):
        return f"{probe} is not writable"
    return None


def _error(message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return 2


def _write_csv(path: Path, columns: list[str] | tuple[str, ...], rows: list[dict]) -> Path:
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    return path


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:  # noqa: ARG001
    print(f"{PROG}: warning: {message}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from predictor.evaluation.evaluate import evaluate, summary_rows
    from predictor.evaluation.metrics import RESULT_COLUMNS, SUMMARY_COLUMNS
    from predictor.registry import PREDICTORS
    from predictor.traces.types import TraceFormatError

    unknown = [m for m in args.method if m not in PREDICTORS]
    if unknown:
        return _error(f"--predictor: unknown method {', '.join(unknown)}; choose from {', '.join(PREDICTORS)}")
    out: Path = args.out
    bad_out = _unwritable_dir(out)  # before the evaluation: a bad --out is said at once, not after minutes
    if bad_out:
        return _error(f"--out {out}: {bad_out}")
    previous = warnings.showwarning
    warnings.showwarning = _show_warning
    try:
        result = evaluate(
            args.traces,
            args.method,
            args.lat,
            metric=args.metric,
            protocol=args.protocol,
            step_ms=args.step_ms,
            n_samples=args.samples,
            progress=not args.quiet,
            autoreg_train=args.autoreg_train,
            gap_s=args.gap_ms / 1e3,
            trace_format=args.trace_format,
            scene_settings=args.scene_settings,
        )
    except TraceFormatError as exc:
        return _error(str(exc))
    except (FileNotFoundError, ValueError) as exc:
        return _error(str(exc))
    finally:
        warnings.showwarning = previous

    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return _error(f"--out {out}: cannot create the output directory ({exc.strerror})")
    written = [_write_csv(out / "results.csv", RESULT_COLUMNS, result.rows)]
    summary = summary_rows(result)
    summary_columns = ["method", "lat_ms", "n_traces", *SUMMARY_COLUMNS, "n_scored", "n_skipped_gap"]
    written.append(_write_csv(out / "summary.csv", summary_columns, summary))
    if result.protocol == "online":
        skipped = [
            {
                "method": e.method,
                "trace": e.trace,
                "lat_ms": e.lat_ms,
                "n_scored": len(e.pos_err_m),
                "n_skipped_gap": e.skipped,
            }
            for e in result.errors
        ]
        cols = ["method", "trace", "lat_ms", "n_scored", "n_skipped_gap"]
        written.append(_write_csv(out / "online_skipped.csv", cols, skipped))
    try:
        from predictor.evaluation.report import write_all
    except ImportError as exc:
        print(f"{PROG}: warning: no ttests.csv, figures or report ({exc})", file=sys.stderr)
    else:
        written.extend(write_all(result, out, figures=not args.no_figures, box_lat_ms=args.box_lat))
    if not args.quiet:
        _print_summary(result, summary)
        print(f"wrote {', '.join(str(p) for p in written)}")
    return 0


def _print_summary(result, summary: list[dict]) -> None:
    trained = f", autoreg fitted on {result.autoreg_trained_on!r}" if result.autoreg_trained_on else ""
    print(
        f"{len(result.traces)} traces, protocol {result.protocol}, metric {result.metric}{trained}; mean over traces:"
    )
    print(f"{'method':<14}{'LAT ms':>7}{'MAE pos mm':>12}{'MAE ang deg':>13}{'max ang deg':>13}{'n>45':>7}")
    for row in summary:
        print(
            f"{row['method']:<14}{row['lat_ms']:>7}{row['mae_pos_m'] * 1e3:>12.3f}{row['mae_ang_deg']:>13.3f}"
            f"{row['max_ang_deg']:>13.2f}{row['n_gt45']:>7.1f}"
        )
