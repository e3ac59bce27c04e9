"""Welch two-sample t-tests of each predictor's errors against the baseline's (no prediction).

For every method other than the baseline, every trace and every look-ahead time (LAT, ms), and for both
quantities (``pos``: position error in m, ``ang``: angular error in deg), the method's per-prediction errors
are compared with the baseline's on the same trace and LAT by ``scipy.stats.ttest_ind(equal_var=False)``
(Welch's test: unequal variances, unpaired). Non-finite errors are left out. A negative ``t`` means the
method's mean error is lower than the baseline's.
"""

from __future__ import annotations

import csv
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import astuple, dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy.stats import ttest_ind

if TYPE_CHECKING:
    from predictor.evaluation.evaluate import RunErrors

BASELINE = "baseline"

#: the quantities tested: name -> RunErrors attribute
QUANTITIES = {"pos": "pos_err_m", "ang": "ang_err_deg"}


@dataclass(frozen=True)
class TTestRow:
    """One Welch test: ``method`` against the baseline on one trace, LAT and quantity.

    Attributes:
        method, trace, lat_ms: which run (LAT in milliseconds).
        quantity: ``pos`` (position error, m) or ``ang`` (angular error, deg).
        mean_method, mean_baseline: mean error of the method and of the baseline (m or deg).
        t: Welch's t statistic (method minus baseline); NaN when undefined (fewer than 2 values, no variance).
        p: two-sided p-value; NaN when undefined.
        n_method, n_baseline: how many finite errors went in.
    """

    method: str
    trace: str
    lat_ms: int
    quantity: str
    mean_method: float
    mean_baseline: float
    t: float
    p: float
    n_method: int
    n_baseline: int


COLUMNS = [f.name for f in fields(TTestRow)]


def welch(method_errors: np.ndarray, baseline_errors: np.ndarray) -> tuple[float, float, int, int]:
    """Welch's t and two-sided p of ``method_errors`` against ``baseline_errors`` (finite values only)."""
    a = np.asarray(method_errors, dtype=float).reshape(-1)
    b = np.asarray(baseline_errors, dtype=float).reshape(-1)
    a = a[np.isfinite(a)]
    b = b[np.isfinite(b)]
    if a.size < 2 or b.size < 2:
        return float("nan"), float("nan"), int(a.size), int(b.size)
    with warnings.catch_warnings():
        # identical constant samples (zero error everywhere) have no variance: scipy warns, returns NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        res = ttest_ind(a, b, equal_var=False)
    return float(res.statistic), float(res.pvalue), int(a.size), int(b.size)


def _finite_mean(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float).reshape(-1)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else float("nan")


def ttests_against_baseline(errors: Sequence[RunErrors], baseline: str = BASELINE) -> list[TTestRow]:
    """Welch tests of every non-baseline run against the baseline run with the same trace and LAT.

    Returns no rows when no baseline run is among ``errors``; raises ValueError when a method's run has no
    baseline counterpart while others do (an inconsistent evaluation).
    """
    base = {(e.trace, int(e.lat_ms)): e for e in errors if e.method == baseline}
    if not base:
        return []
    rows: list[TTestRow] = []
    for e in errors:
        if e.method == baseline:
            continue
        key = (e.trace, int(e.lat_ms))
        if key not in base:
            raise ValueError(
                f"no {baseline} run for trace {e.trace!r} at LAT {e.lat_ms} ms to test {e.method!r} against"
            )
        b = base[key]
        for quantity, attr in QUANTITIES.items():
            x, y = getattr(e, attr), getattr(b, attr)
            t, p, n_x, n_y = welch(x, y)
            rows.append(
                TTestRow(e.method, e.trace, int(e.lat_ms), quantity, _finite_mean(x), _finite_mean(y), t, p, n_x, n_y)
            )
    return rows


def significance_mark(p: float) -> str:
    """``***`` p < 0.001, ``**`` p < 0.01, ``*`` p < 0.05, ``n.s.`` otherwise, ``-`` when p is undefined."""
    if not np.isfinite(p):
        return "-"
    if p < 0.001:
        return "***"
    if p < 0.01:
        return "**"
    if p < 0.05:
        return "*"
    return "n.s."


def write_ttests_csv(rows: Iterable[TTestRow], path: Path) -> Path:
    """Write the rows to ``path`` as CSV with the columns of :class:`TTestRow` (header only when empty)."""
    path = Path(path)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for row in rows:
            w.writerow([repr(v) if isinstance(v, float) else v for v in astuple(row)])
    return path
