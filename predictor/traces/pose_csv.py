"""The two formats with one pose per line: HoloLens raw and vvcast (docs/traces.md). Reader and writer.

- HoloLens raw: header ``timestamp,x,y,z,qx,qy,qz,qw``; ``timestamp`` in .NET ticks (100 ns), not evenly spaced;
  position in metres; quaternion scalar last. ``t_s = (ticks - first ticks) / 1e7``.
- vvcast: optional ``#`` comment lines, then header ``t_s,x_m,y_m,z_m,qx,qy,qz,qw``: time in seconds, position in
  metres, unit quaternion scalar last (the header names the order).

They differ only in the time column, so one reader serves both. A last line with too few columns (a recording cut
off mid-write) is dropped with a :class:`~predictor.traces.types.TraceWarning`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from predictor.traces.csv_rows import require_columns, split_rows
from predictor.traces.formats import HOLOLENS_COLUMNS, VVCAST_COLUMNS
from predictor.traces.types import Trace, TraceFormatError

VVCAST_COMMENT = "# vvcast trace v1 (docs/traces.md): t_s in s, x_m y_m z_m in m, qx qy qz qw unit quaternion"
TICKS_PER_S = 10_000_000
#: how far a quaternion's norm may be from 1 before the file is rejected
QUAT_NORM_TOLERANCE = 1e-3


def _bad_value(path: Path, line: int, column: str, text: str, integer: bool) -> TraceFormatError:
    kind = "an integer (.NET ticks)" if integer else "a finite number"
    return TraceFormatError(path, line, f"column {column!r}: expected {kind}, found {text.strip()!r}")


def read_pose_csv(
    path: Path, fmt: str, header: list[str], header_line: int, data: list[tuple[int, str]], stacklevel: int = 2
) -> Trace:
    """The trace of a HoloLens raw (``fmt="hololens"``) or vvcast (``"vvcast"``) file whose header line
    ``header_line`` has the column names ``header`` and whose data lines are ``data`` (``(line number, text)``,
    comments and blank lines left out). ``stacklevel``: the dropped-line warning's, counted from the caller.

    Raises:
        TraceFormatError: with the file, line and what was expected, for any malformed content.
    """
    columns = HOLOLENS_COLUMNS if fmt == "hololens" else VVCAST_COLUMNS
    require_columns(path, header_line, set(header), columns, f"{fmt} header (expected {','.join(columns)})")
    index = [header.index(c) for c in columns]
    rows, fields = split_rows(path, data, len(header), stacklevel=stacklevel + 1)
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
        start_ticks: int | None = int(ticks[0])
        t_s = (ticks - ticks[0]).astype(float) / TICKS_PER_S
    else:
        start_ticks = None
        t_s = np.array(times_list, dtype=float)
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
