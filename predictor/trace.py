"""Head-motion traces: the value type, readers and writers for the two file formats, gaps and interpolation.

Formats (docs/traces.md):
- HoloLens raw: header ``timestamp,x,y,z,qx,qy,qz,qw``; ``timestamp`` in .NET ticks (100 ns), not evenly spaced;
  position in metres; quaternion scalar last. ``t_s = (ticks - first ticks) / 1e7``.
- vvcast: optional ``#`` comment lines, then header ``t_s,x_m,y_m,z_m,qx,qy,qz,qw``: time in seconds, position in
  metres, unit quaternion scalar last (the header names the order).

The reader detects the format from the header. Bad files raise :class:`TraceFormatError` naming the file, the line
and what was expected. A last line with too few columns (a recording cut off mid-write) is dropped with a
:class:`TraceWarning`.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from predictor.quaternion import slerp
from predictor.trace_options import TRACE_FORMATS as _TRACE_FORMATS

HOLOLENS_COLUMNS = ("timestamp", "x", "y", "z", "qx", "qy", "qz", "qw")
VVCAST_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "qx", "qy", "qz", "qw")
VVCAST_COMMENT = "# vvcast trace v1 (docs/traces.md): t_s in s, x_m y_m z_m in m, qx qy qz qw unit quaternion"
TICKS_PER_S = 10_000_000
#: how far a quaternion's norm may be from 1 before the file is rejected
QUAT_NORM_TOLERANCE = 1e-3


class TraceFormatError(ValueError):
    """A trace file that cannot be read. ``path`` and ``line`` (1-based, or None) say where."""

    def __init__(self, path: Path | str | None, line: int | None, message: str) -> None:
        self.path = Path(path) if path is not None else None
        self.line = line
        self.message = message
        where = str(self.path) if self.path is not None else "<trace>"
        if line is not None:
            where = f"{where}:{line}"
        super().__init__(f"{where}: {message}")


class TraceWarning(UserWarning):
    """Something in a trace file was tolerated (for example a short last line that was dropped)."""


@dataclass
class Trace:
    """A recorded head-motion trace.

    Attributes:
        name: short name (the file's stem when read from a file).
        t_s: (N,) sample times in seconds, strictly increasing, starting anywhere (0 for HoloLens files).
        position_m: (N, 3) positions in metres (HoloLens/Unity frame).
        orientation_xyzw: (N, 4) orientation quaternions, scalar last, as recorded (unit within 1e-3).
        source: the file it was read from, if any.
        start_ticks: for HoloLens files, the first sample's .NET ticks (so the file can be written back).
    """

    name: str
    t_s: np.ndarray
    position_m: np.ndarray
    orientation_xyzw: np.ndarray
    source: Path | None = None
    start_ticks: int | None = field(default=None)

    def __post_init__(self) -> None:
        self.t_s = np.asarray(self.t_s, dtype=float).reshape(-1)
        self.position_m = np.asarray(self.position_m, dtype=float).reshape(-1, 3)
        self.orientation_xyzw = np.asarray(self.orientation_xyzw, dtype=float).reshape(-1, 4)
        n = len(self.t_s)
        if len(self.position_m) != n or len(self.orientation_xyzw) != n:
            raise ValueError(
                f"trace {self.name!r}: {n} times but {len(self.position_m)} positions and "
                f"{len(self.orientation_xyzw)} orientations"
            )

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self) else 0.0

    def slice(self, start: int, stop: int | None = None) -> Trace:
        """The samples ``start:stop`` as a new trace (same name and source)."""
        return Trace(
            self.name,
            self.t_s[start:stop].copy(),
            self.position_m[start:stop].copy(),
            self.orientation_xyzw[start:stop].copy(),
            self.source,
            self.start_ticks,
        )


#: what ``load_trace(path, fmt=...)`` accepts: ``auto`` detects the format from the header line
TRACE_FORMATS = _TRACE_FORMATS


def _detect(header: list[str], path: Path, line: int, fmt: str = "auto") -> tuple[str, tuple[str, ...]]:
    from predictor.eyenavgs import is_eyenavgs_header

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
    if detected == "eyenavgs":
        return detected, ()
    fmt, columns = detected, (HOLOLENS_COLUMNS if detected == "hololens" else VVCAST_COLUMNS)
    require_columns(path, line, names, columns, f"{fmt} header (expected {','.join(columns)})")
    return fmt, columns


def require_columns(path: Path, line: int, header: Sequence[str], columns: Sequence[str], where: str) -> None:
    """TraceFormatError at ``path:line`` naming every one of ``columns`` that ``header`` lacks, "in the
    ``where``" (e.g. ``"hololens header (expected a,b)"``)."""
    missing = [c for c in columns if c not in header]
    if missing:
        raise TraceFormatError(
            path,
            line,
            f"missing column{'s' if len(missing) > 1 else ''} {', '.join(repr(m) for m in missing)} in the {where}",
        )


def _bad_value(path: Path, line: int, column: str, text: str, integer: bool) -> TraceFormatError:
    kind = "an integer (.NET ticks)" if integer else "a finite number"
    return TraceFormatError(path, line, f"column {column!r}: expected {kind}, found {text.strip()!r}")


def split_rows(
    path: Path, rows: list[tuple[int, str]], n_cols: int, stacklevel: int = 2
) -> tuple[list[tuple[int, str]], list[list[str]]]:
    """The data lines ``(line number, text)`` of a CSV trace and their fields: a short last line (a recording cut
    off mid-write) is dropped with a :class:`TraceWarning`; any other line without ``n_cols`` columns is a
    :class:`TraceFormatError` naming its line. ``stacklevel`` is the warning's, counted from the caller."""
    if rows and len(rows[-1][1].split(",")) < n_cols:
        warnings.warn(
            TraceWarning(
                f"{path}:{rows[-1][0]}: dropped a short last line ({len(rows[-1][1].split(','))} of {n_cols} "
                "columns; the recording stopped mid-write)"
            ),
            stacklevel=stacklevel + 1,
        )
        rows = rows[:-1]
    fields = [r.split(",") for _, r in rows]
    for (number, _), f in zip(rows, fields, strict=True):
        if len(f) != n_cols:
            raise TraceFormatError(path, number, f"expected {n_cols} columns, found {len(f)}")
    return rows, fields


def load_trace(path: Path | str, fmt: str = "auto", scene_settings: Path | str | None = None) -> Trace:
    """Read a HoloLens raw, vvcast or EyeNavGS raw trace file (``fmt="auto"``: detected from the header line).

    EyeNavGS recordings are read by :func:`predictor.eyenavgs.load_eyenavgs` (``scene_settings``: the dataset's
    ``scene_setting.csv``, by default found beside the recording or its scene folder).

    Raises:
        TraceFormatError: with the file, line and what was expected, for any malformed content.
    """
    if fmt not in TRACE_FORMATS:
        raise ValueError(f"unknown trace format {fmt!r}; choose from {', '.join(TRACE_FORMATS)}")
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise TraceFormatError(path, None, f"expected a UTF-8 text CSV file ({exc.reason})") from None
    except OSError as exc:
        raise TraceFormatError(path, None, f"cannot read the file ({exc.strerror})") from None
    lines = text.splitlines()
    # (file line number, content) of every line that is not blank and not a comment
    numbered = [(i + 1, s) for i, s in enumerate(lines) if s.strip() and not s.lstrip().startswith("#")]
    if not numbered:
        raise TraceFormatError(path, None, "the file is empty: expected a header line and at least 2 samples")
    header_line, header_text = numbered[0]
    header = [h.strip() for h in header_text.split(",")]
    fmt, columns = _detect(header, path, header_line, fmt)
    if fmt == "eyenavgs":
        from predictor.eyenavgs import load_eyenavgs

        return load_eyenavgs(path, scene_settings, text=text)
    index = [header.index(c) for c in columns]
    n_cols = len(header)
    rows, fields = split_rows(path, numbered[1:], n_cols, stacklevel=2)
    if len(rows) < 2:
        raise TraceFormatError(path, None, f"expected at least 2 samples, found {len(rows)}")
    hololens = fmt == "hololens"
    i_time, i_vals = index[0], index[1:]
    try:
        times_list = [(int if hololens else float)(f[i_time]) for f in fields]
        values = np.array([[float(f[i]) for i in i_vals] for f in fields])
        ok = bool(np.isfinite(values).all()) and (hololens or bool(np.isfinite(times_list).all()))
    except ValueError:
        ok = False
    if not ok:  # find the first offending cell, for the message
        for (number, _), f in zip(rows, fields, strict=True):
            for j, c in enumerate(columns):
                cell = f[index[j]].strip()
                try:
                    v = int(cell) if (j == 0 and hololens) else float(cell)
                except ValueError:
                    raise _bad_value(path, number, c, cell, j == 0 and hololens) from None
                if not np.isfinite(v):
                    raise _bad_value(path, number, c, cell, False)
        raise TraceFormatError(path, None, "unreadable numbers")  # unreachable: the scan above finds the cell
    if hololens:
        ticks = np.array(times_list, dtype=np.int64)
    else:
        times = np.array(times_list, dtype=float)
    if hololens:
        start_ticks = int(ticks[0])
        t_s = (ticks - ticks[0]).astype(float) / TICKS_PER_S
    else:
        start_ticks = None
        t_s = times
    steps = np.diff(t_s)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise TraceFormatError(
            path,
            rows[k][0],
            f"time {t_s[k]:.7f} s is not after the previous sample's {t_s[k - 1]:.7f} s (times must increase)",
        )
    q = values[:, 3:7]
    norms = np.linalg.norm(q, axis=1)
    off = np.flatnonzero(np.abs(norms - 1.0) > QUAT_NORM_TOLERANCE)
    if off.size:
        k = int(off[0])
        raise TraceFormatError(
            path,
            rows[k][0],
            f"quaternion (qx,qy,qz,qw) has norm {norms[k]:.6g}; expected 1 within {QUAT_NORM_TOLERANCE:g}",
        )
    return Trace(path.stem, t_s, values[:, 0:3], q, path, start_ticks)


def write_trace(trace: Trace, path: Path | str, fmt: str = "vvcast") -> Path:
    """Write ``trace`` as a vvcast (``fmt="vvcast"``) or HoloLens raw (``fmt="hololens"``) CSV file.

    HoloLens ticks are ``start_ticks + round(t_s * 1e7)`` (``start_ticks`` 0 when the trace has none).
    """
    path = Path(path)
    if fmt == "vvcast":
        header = VVCAST_COMMENT + "\n" + ",".join(VVCAST_COLUMNS)
        times = [repr(float(t)) for t in trace.t_s]
    elif fmt == "hololens":
        header = ",".join(HOLOLENS_COLUMNS)
        start = trace.start_ticks or 0
        times = [str(start + int(round(t * TICKS_PER_S))) for t in trace.t_s]
    else:
        raise ValueError(f"unknown trace format {fmt!r}; expected 'vvcast' or 'hololens'")
    body = np.hstack([trace.position_m, trace.orientation_xyzw])
    out = [header]
    out.extend(t + "," + ",".join(repr(float(v)) for v in row) for t, row in zip(times, body, strict=True))
    path.write_text("\n".join(out) + "\n", encoding="utf-8")
    return path


def find_gaps(trace: Trace, threshold_s: float) -> list[tuple[float, float]]:
    """The intervals ``(start_s, end_s)`` between consecutive samples that are more than ``threshold_s`` apart."""
    steps = np.diff(trace.t_s)
    idx = np.flatnonzero(steps > threshold_s)
    return [(float(trace.t_s[i]), float(trace.t_s[i + 1])) for i in idx]


def interpolate(trace: Trace, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pose at times ``t_s`` (within the trace): position linearly, orientation by SLERP (scipy's computation,
    :func:`predictor.quaternion.slerp`).

    Returns ``(position_m (M, 3), orientation_xyzw (M, 4))``; the quaternions are unit, scalar last.
    """
    t = np.asarray(t_s, dtype=float).reshape(-1)
    if t.size and (t.min() < trace.t_s[0] or t.max() > trace.t_s[-1]):
        raise ValueError(
            f"trace {trace.name!r}: cannot interpolate outside [{trace.t_s[0]}, {trace.t_s[-1]}] s "
            f"(asked for {t.min()}..{t.max()} s)"
        )
    pos = np.column_stack([np.interp(t, trace.t_s, trace.position_m[:, i]) for i in range(3)])
    return pos, slerp(trace.t_s, trace.orientation_xyzw, t)
