"""The trace-reading options shared by the commands that read trace files (``vvcast eval``, ``vvcast replay``).

    parser = argparse.ArgumentParser()
    add_trace_format_arguments(parser)          # --format {auto,hololens,vvcast,eyenavgs}, --scene-settings PATH
    args = parser.parse_args()
    trace = load_trace_from_args(args.trace, args)   # predictor.traces.loader.load_trace with those options

``trace_format_options(args)`` gives the same options as keyword arguments of
:func:`predictor.traces.loader.load_trace` (``fmt``, ``scene_settings``). Building the parser loads no numpy: the
loader is imported only when a trace is read.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from predictor.traces.formats import TRACE_FORMATS

if TYPE_CHECKING:
    from predictor.traces.types import Trace


def add_trace_format_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--format`` (dest ``trace_format``) and ``--scene-settings`` (dest ``scene_settings``) to ``parser``."""
    parser.add_argument(
        "--format",
        dest="trace_format",
        choices=TRACE_FORMATS,
        default="auto",
        help="trace file format (default auto: detected from each file's header line; docs/traces.md)",
    )
    parser.add_argument(
        "--scene-settings",
        type=Path,
        default=None,
        metavar="PATH",
        help="EyeNavGS recordings: the dataset's scene_setting.csv (default: found beside the recording, its "
        "scene folder or that folder's parent)",
    )


def trace_format_options(args: argparse.Namespace) -> dict[str, Any]:
    """``{"fmt": ..., "scene_settings": ...}`` from parsed arguments (defaults when the options are absent)."""
    return {"fmt": getattr(args, "trace_format", "auto"), "scene_settings": getattr(args, "scene_settings", None)}


def load_trace_from_args(path: Path | str, args: argparse.Namespace) -> Trace:
    """:func:`predictor.traces.loader.load_trace` with the options of :func:`add_trace_format_arguments`."""
    from predictor.traces.loader import load_trace

    return load_trace(path, **trace_format_options(args))
