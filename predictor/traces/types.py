"""The trace value type and what every reader raises or warns.

A bad file raises :class:`TraceFormatError` naming the file, the line and what was expected; something a reader
tolerates (a short last line, a lone last eye row) is dropped with a :class:`TraceWarning`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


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
        name: short name (the file's stem when read from a file; ``SCENE/USER`` for EyeNavGS recordings).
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
