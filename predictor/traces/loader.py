"""Loading traces: one file (its format detected from the header line and handed to that format's reader), or the
traces of files and directories as one set by name.

    trace = load_trace("1.csv")                             # HoloLens raw, vvcast or EyeNavGS raw
    traces = load_traces(["../shared/traces/hololens"])     # {name: Trace}, in natural order (1, 2, ..., 10)
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from pathlib import Path

from predictor.traces.csv_rows import read_text
from predictor.traces.eyenavgs import is_eyenavgs_header, load_eyenavgs
from predictor.traces.formats import HOLOLENS_COLUMNS, TRACE_FORMATS, VVCAST_COLUMNS
from predictor.traces.pose_csv import read_pose_csv
from predictor.traces.types import Trace, TraceFormatError

#: files in a trace directory that are not traces (an EyeNavGS dataset's scene settings)
NOT_TRACES = ("scene_setting.csv",)


def detect_format(header: list[str], path: Path, line: int, fmt: str = "auto") -> str:
    """The format (``hololens``, ``vvcast``, ``eyenavgs``) a header line's column names say; with ``fmt`` other
    than ``auto``, a :class:`TraceFormatError` when it is not that one."""
    names = set(header)
    if is_eyenavgs_header(header):
        detected = "eyenavgs"
    elif "timestamp" in names:
        detected = "hololens"
    elif "t_s" in names:
        detected = "vvcast"
    else:
        detected = None
    if fmt != "auto" and detected != fmt:
        found = f"a {detected} header" if detected else "neither"
        raise TraceFormatError(
            path, line, f"expected a {fmt} header line (--format {fmt}), found {found}: {','.join(header)!r}"
        )
    if detected is None:
        raise TraceFormatError(
            path,
            line,
            f"expected a header line {','.join(HOLOLENS_COLUMNS)!r} (HoloLens) or "
            f"{','.join(VVCAST_COLUMNS)!r} "
            f"(vvcast), or an EyeNavGS header with ViewIndex and Timestamp, found {','.join(header)!r}",
        )
    return detected


def load_trace(path: Path | str, fmt: str = "auto", scene_settings: Path | str | None = None) -> Trace:
    """Read a HoloLens raw, vvcast or EyeNavGS raw trace file (``fmt="auto"``: detected from the header line).

    EyeNavGS recordings are read by :func:`predictor.traces.eyenavgs.load_eyenavgs` (``scene_settings``: the
    dataset's ``scene_setting.csv``, by default found beside the recording or its scene folder).

    Raises:
        TraceFormatError: with the file, line and what was expected, for any malformed content.
    """
    if fmt not in TRACE_FORMATS:
        raise ValueError(f"unknown trace format {fmt!r}; choose from {', '.join(TRACE_FORMATS)}")
    path = Path(path)
    text = read_text(path)
    lines = text.splitlines()
    # (file line number, content) of every line that is not blank and not a comment
    numbered = [(i + 1, s) for i, s in enumerate(lines) if s.strip() and not s.lstrip().startswith("#")]
    if not numbered:
        raise TraceFormatError(path, None, "the file is empty: expected a header line and at least 2 samples")
    header_line, header_text = numbered[0]
    header = [h.strip() for h in header_text.split(",")]
    fmt = detect_format(header, path, header_line, fmt)
    if fmt == "eyenavgs":
        return load_eyenavgs(path, scene_settings, text=text)
    return read_pose_csv(path, fmt, header, header_line, numbered[1:], stacklevel=2)


def _natural_key(path: Path) -> tuple:
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", path.stem)), path.name


def _trace_files(directory: Path) -> list[Path]:
    return sorted((f for f in directory.glob("*.csv") if f.is_file() and f.name not in NOT_TRACES), key=_natural_key)


def collect_trace_paths(paths: Iterable[Path | str]) -> list[Path]:
    """Files as given; a directory contributes its ``*.csv`` files in natural order (1, 2, ..., 10), or, when it
    has none, those of its sub-directories (an EyeNavGS dataset's scene folders), folder by folder in name order.
    ``scene_setting.csv`` is never a trace."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = _trace_files(p)
            if not found:
                for sub in sorted((d for d in p.iterdir() if d.is_dir()), key=lambda d: d.name):
                    found.extend(_trace_files(sub))
            if not found:
                raise FileNotFoundError(f"{p}: no *.csv trace files in this directory or its sub-directories")
            out.extend(found)
        elif p.exists():
            out.append(p)
        else:
            raise FileNotFoundError(f"{p}: no such file or directory")
    return out


def load_traces(
    paths_or_traces: Iterable[Path | str | Trace] | Path | str | Trace,
    trace_format: str = "auto",
    scene_settings: Path | str | None = None,
) -> dict[str, Trace]:
    """Traces by name (file stem; ``SCENE/USER`` for EyeNavGS recordings), in the order given. Raises
    TraceFormatError for a bad file. ``trace_format``, ``scene_settings``: as :func:`load_trace`'s ``fmt`` and
    ``scene_settings``."""
    if isinstance(paths_or_traces, str | Path | Trace):
        paths_or_traces = [paths_or_traces]
    traces: dict[str, Trace] = {}
    for item in paths_or_traces:
        batch = (
            [item]
            if isinstance(item, Trace)
            else [load_trace(p, trace_format, scene_settings) for p in collect_trace_paths([item])]
        )
        for trace in batch:
            if trace.name in traces:
                raise ValueError(
                    f"two traces are named {trace.name!r} ({trace.source} and {traces[trace.name].source})"
                )
            traces[trace.name] = trace
    return traces
