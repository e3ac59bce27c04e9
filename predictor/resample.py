"""Resampling raw, unevenly spaced traces onto a fixed time step.

Two procedures:
- :func:`resample_paper` is the published evaluation's exact preprocessing (see ../shared/anchors/README.md):
  drop the file's last sample, average positions into ``step``-wide bins from t = 0 (pandas
  ``resample().mean()``), fill empty bins by linear interpolation between bins, place each bin's value at its
  start, SLERP the orientation at the bin starts, keep the first ``n_samples``. It uses samples up to one bin
  after a time, so it leaks a little future data; it exists to reproduce the paper.
- :func:`resample_interp` interpolates at the grid times: position linearly, orientation by SLERP (scipy).

Both return a new :class:`~predictor.traces.types.Trace` with scalar-last quaternions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from predictor.traces.sampling import find_gaps, interpolate
from predictor.traces.types import Trace


def _check_step(step_s: float) -> None:
    if not step_s > 0:
        raise ValueError(f"the resampling step must be positive, got {step_s} s")


def resample_paper(trace: Trace, step_ms: float = 5.0, n_samples: int | None = 12001) -> Trace:
    """The paper's preprocessing (pandas-bin mean for position, SLERP for orientation), exactly.

    Times are handled in integer nanoseconds as the reference did. ``n_samples=None`` keeps every bin.
    """
    _check_step(step_ms)
    if len(trace) < 3:
        raise ValueError(f"trace {trace.name!r}: the paper's procedure needs at least 3 samples, has {len(trace)}")
    raw = trace.slice(0, len(trace) - 1)  # the reference always drops the file's last line
    t_ns = np.rint((raw.t_s - raw.t_s[0]) * 1e9).astype(np.int64)
    step_ns = int(round(step_ms * 1e6))
    if abs(step_ns - step_ms * 1e6) > 1e-6:
        raise ValueError(f"the paper's procedure needs a whole number of nanoseconds per step, got {step_ms} ms")
    bins = t_ns // step_ns
    n_bins = int(bins[-1]) + 1
    counts = np.bincount(bins, minlength=n_bins)
    filled = counts > 0
    pos = np.empty((n_bins, 3))
    idx = np.arange(n_bins)
    for i in range(3):
        sums = np.bincount(bins, weights=raw.position_m[:, i], minlength=n_bins)
        mean = sums[filled] / counts[filled]
        pos[filled, i] = mean
        pos[~filled, i] = np.interp(idx[~filled], idx[filled], mean)
    starts_ns = idx * step_ns
    slerp = Slerp(t_ns.astype(float), Rotation.from_quat(raw.orientation_xyzw))
    quat = slerp(starts_ns.astype(float)).as_quat()
    keep = n_bins if n_samples is None else min(n_bins, int(n_samples))
    return Trace(
        trace.name,
        trace.t_s[0] + starts_ns[:keep] / 1e9,
        pos[:keep],
        quat[:keep],
        trace.source,
        trace.start_ticks,
    )


def resample_interp(trace: Trace, step_s: float, n_samples: int | None = None) -> Trace:
    """Interpolate ``trace`` at ``t0, t0 + step_s, ...`` up to its last sample (or ``n_samples`` of them)."""
    _check_step(step_s)
    n = int(np.floor(trace.duration_s / step_s + 1e-9)) + 1
    if n_samples is not None:
        n = min(n, int(n_samples))
    t = trace.t_s[0] + np.arange(n) * step_s
    t[-1] = min(t[-1], trace.t_s[-1])
    pos, quat = interpolate(trace, t)
    return Trace(trace.name, t, pos, quat, trace.source, trace.start_ticks)


@dataclass(frozen=True)
class GapReport:
    """Gaps between consecutive samples longer than a threshold.

    Attributes:
        threshold_s: the threshold in seconds.
        gaps: ``(start_s, end_s)`` of each gap.
        median_step_s: the median time between samples.
    """

    threshold_s: float
    gaps: list[tuple[float, float]]
    median_step_s: float

    @property
    def longest_s(self) -> float:
        return max((b - a for a, b in self.gaps), default=0.0)

    @property
    def total_s(self) -> float:
        return float(sum(b - a for a, b in self.gaps))

    def describe(self) -> str:
        if not self.gaps:
            return f"no gaps over {self.threshold_s * 1e3:g} ms (median step {self.median_step_s * 1e3:.2f} ms)"
        return (
            f"{len(self.gaps)} gap(s) over {self.threshold_s * 1e3:g} ms, "
            f"longest {self.longest_s * 1e3:.1f} ms, "
            f"{self.total_s:.3f} s in all (median step {self.median_step_s * 1e3:.2f} ms)"
        )


def gap_report(trace: Trace, threshold_s: float = 0.1) -> GapReport:
    """Report the gaps in ``trace`` longer than ``threshold_s`` seconds."""
    steps = np.diff(trace.t_s)
    return GapReport(threshold_s, find_gaps(trace, threshold_s), float(np.median(steps)) if steps.size else 0.0)
