"""``vvcast report RUN.json [MORE.json ...] --out PAGE.html``: the HTML report (headset.report) of replays
already written by ``vvcast replay --json``; several runs are laid side by side, the first the reference.

Exit codes: 0 written; 2 bad arguments, a file that cannot be read or is not a replay's JSON, or an output that
cannot be written.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from server.cli_common import UsageError, add_quiet, check_output_file, print_error


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", type=Path, nargs="+", metavar="RUN.json", help="replays (vvcast replay --json)")
    parser.add_argument("--out", type=Path, required=True, metavar="PAGE.html", help="the report to write")
    parser.add_argument(
        "--label",
        action="append",
        default=None,
        metavar="NAME",
        help="a run's name in the report, once per run in order (default: its predictor and what else differs)",
    )
    parser.add_argument("--title", default=None, help="the page's title")
    add_quiet(parser, "no line saying what was written")


def run(args: argparse.Namespace) -> int:
    from headset.report import ReportError, load_run, write_report  # matplotlib only when it runs

    check_output_file(args.out, "--out", create_parents=True)
    labels = args.label or []
    if len(labels) > len(args.runs):
        raise UsageError(f"{len(labels)} --label for {len(args.runs)} runs")
    try:
        runs = [load_run(path, labels[i] if i < len(labels) else None) for i, path in enumerate(args.runs)]
        out = write_report(runs, args.out, args.title)
    except ReportError as exc:
        raise UsageError(exc) from None
    except OSError as exc:
        raise UsageError(f"--out {args.out}: cannot write it: {exc.strerror or exc}") from None
    if not args.quiet:
        print(f"vvcast report: {len(runs)} run{'s' if len(runs) > 1 else ''} -> {out}")
    return 0


def write_replay_report(data: dict, out: Path, json_path: Path | None) -> bool:
    """``vvcast replay --report``: the report of the run just made (its JSON object); False (and one line on stderr)
    when it cannot be written."""
    from headset.report import ReportError, run_from_json, write_report

    try:
        write_report([run_from_json(data, source=None if json_path is None else str(json_path))], out)
    except (ReportError, OSError) as exc:
        print_error("vvcast replay", f"--report {out}: cannot write it: {getattr(exc, 'strerror', None) or exc}")
        return False
    return True
