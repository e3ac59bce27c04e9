"""The trace file formats' names and header columns (docs/traces.md).

Plain tuples, no numpy: the command-line options (:mod:`predictor.traces.options`) are built from them before any
trace is read.
"""

from __future__ import annotations

#: what ``load_trace(path, fmt=...)`` reads; ``auto`` detects each file's format from its header line
TRACE_FORMATS = ("auto", "hololens", "vvcast", "eyenavgs")
#: HoloLens raw: ``timestamp`` in .NET ticks (100 ns), position in metres, quaternion scalar last
HOLOLENS_COLUMNS = ("timestamp", "x", "y", "z", "qx", "qy", "qz", "qw")
#: vvcast: time in seconds, position in metres, unit quaternion scalar last
VVCAST_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "qx", "qy", "qz", "qw")
#: the EyeNavGS columns the reader needs (the files also hold FOV1..4, GazePos*, GazeQ*, which are ignored)
EYENAVGS_COLUMNS = (
    "ViewIndex",
    "PositionX",
    "PositionY",
    "PositionZ",
    "QuaternionX",
    "QuaternionY",
    "QuaternionZ",
    "QuaternionW",
    "Timestamp",
)
