"""The pose at any time within a trace (linear position, SLERP orientation), and the gaps between its samples."""

from __future__ import annotations

import numpy as np

from predictor.quaternion import slerp
from predictor.traces.types import Trace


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
