"""What the CSV readers share: reading the text, checking the header's columns, splitting the data lines."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

from predictor.traces.types import TraceFormatError, TraceWarning


def read_text(path: Path, encoding: str = "utf-8") -> str:
    """The file's text; a file that is not UTF-8 text or cannot be read is a :class:`TraceFormatError`."""
    try:
        return path.read_text(encoding=encoding)
    except UnicodeDecodeError as exc:
        raise TraceFormatError(path, None, f"expected a UTF-8 text CSV file ({exc.reason})") from None
    except OSError as exc:
        raise TraceFormatError(path, None, f"cannot read the file ({exc.strerror})") from None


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
