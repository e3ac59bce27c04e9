"""Welch t-tests of each predictor against the baseline: the numbers are scipy's on the same arrays."""

from __future__ import annotations

import csv
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import ttest_ind

from predictor.evaluation.evaluate import EvalResult, RunErrors, evaluate
from predictor.evaluation.ttest import COLUMNS, significance_mark, ttests_against_baseline, welch, write_ttests_csv

RNG = np.random.default_rng(7)


def _run(method: str, trace: str, lat_ms: int, pos: np.ndarray, ang: np.ndarray) -> RunErrors:
    return RunErrors(method=method, trace=trace, lat_ms=lat_ms, pos_err_m=pos, ang_err_deg=ang, skipped=0)


@pytest.fixture(scope="module")
def small_eval(hololens_dir: Path) -> EvalResult:
    """The real evaluation of three real traces, 10 s each, baseline and the paper's Kalman filter."""
    paths = [hololens_dir / f"{i}.csv" for i in (1, 4, 8)]
    return evaluate(paths, ["baseline", "kalman-paper"], [20, 100], n_samples=2001, progress=False)


def test_rows_equal_scipy_welch_on_the_real_errors(small_eval: EvalResult) -> None:
    rows = ttests_against_baseline(small_eval.errors)
    assert len(rows) == 3 * 2 * 2  # traces x LATs x (pos, ang), one method against the baseline
    runs = {(e.method, e.trace, e.lat_ms): e for e in small_eval.errors}
    for r in rows:
        assert r.method == "kalman-paper"
        m, b = runs[("kalman-paper", r.trace, r.lat_ms)], runs[("baseline", r.trace, r.lat_ms)]
        attr = {"pos": "pos_err_m", "ang": "ang_err_deg"}[r.quantity]
        x, y = getattr(m, attr), getattr(b, attr)
        ref = ttest_ind(x, y, equal_var=False)
        assert r.t == float(ref.statistic)
        assert r.p == float(ref.pvalue)
        assert (r.n_method, r.n_baseline) == (len(x), len(y))
        assert r.mean_method == pytest.approx(np.mean(x), rel=1e-12)
        assert r.mean_baseline == pytest.approx(np.mean(y), rel=1e-12)
    # the filter predicts position far better than no prediction at 100 ms on these traces
    pos100 = [r for r in rows if r.quantity == "pos" and r.lat_ms == 100]
    assert all(r.t < 0 and r.p < 1e-6 for r in pos100)


def test_it_is_welch_not_students_test() -> None:
    x = RNG.normal(1.0, 0.1, 200)
    y = RNG.normal(1.05, 1.0, 50)  # very different variances and sizes
    t, p, n_x, n_y = welch(x, y)
    t_by_hand = (x.mean() - y.mean()) / math.sqrt(x.var(ddof=1) / 200 + y.var(ddof=1) / 50)
    assert t == pytest.approx(t_by_hand, rel=1e-12)
    assert t != pytest.approx(float(ttest_ind(x, y).statistic), rel=1e-3)  # Student's pooled variance differs
    assert (n_x, n_y) == (200, 50)


def test_non_finite_errors_are_left_out() -> None:
    x = RNG.normal(0.0, 1.0, 100)
    y = RNG.normal(0.5, 1.0, 80)
    x_nan, y_nan = x.copy(), y.copy()
    x_nan[[3, 17]] = np.nan
    y_nan[5] = np.inf
    t, p, n_x, n_y = welch(x_nan, y_nan)
    ref = ttest_ind(np.delete(x, [3, 17]), np.delete(y, 5), equal_var=False)
    assert (t, p, n_x, n_y) == (float(ref.statistic), float(ref.pvalue), 98, 79)


def test_undefined_tests_give_nan_without_warnings() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        t, p, n_x, n_y = welch(np.zeros(10), np.zeros(10))  # no variance at all
        assert math.isnan(t) and math.isnan(p) and (n_x, n_y) == (10, 10)
        t, p, n_x, n_y = welch(np.array([1.0]), np.array([1.0, 2.0, 3.0]))  # one value
        assert math.isnan(t) and math.isnan(p) and (n_x, n_y) == (1, 3)


def test_every_method_trace_lat_and_quantity_gets_a_row() -> None:
    errors = [
        _run(m, tr, lat, RNG.random(50), RNG.random(50))
        for m in ("baseline", "kalman-paper", "autoreg")
        for tr in ("1", "2")
        for lat in (20, 60)
    ]
    rows = ttests_against_baseline(errors)
    keys = {(r.method, r.trace, r.lat_ms, r.quantity) for r in rows}
    assert len(rows) == len(keys) == 2 * 2 * 2 * 2
    assert {r.method for r in rows} == {"kalman-paper", "autoreg"}


def test_no_baseline_no_rows_and_a_header_only_csv(tmp_path: Path) -> None:
    errors = [_run("kalman-paper", "1", 20, RNG.random(10), RNG.random(10))]
    assert ttests_against_baseline(errors) == []
    path = write_ttests_csv([], tmp_path / "ttests.csv")
    assert path.read_text().splitlines() == [",".join(COLUMNS)]


def test_a_run_without_its_baseline_is_an_error() -> None:
    errors = [
        _run("baseline", "1", 20, RNG.random(10), RNG.random(10)),
        _run("autoreg", "2", 20, RNG.random(10), RNG.random(10)),
    ]
    with pytest.raises(ValueError, match="no baseline run for trace '2' at LAT 20 ms to test 'autoreg'"):
        ttests_against_baseline(errors)


def test_csv_keeps_every_digit(tmp_path: Path) -> None:
    errors = [_run(m, "1", 40, RNG.random(30), RNG.random(30)) for m in ("baseline", "autoreg")]
    rows = ttests_against_baseline(errors)
    path = write_ttests_csv(rows, tmp_path / "ttests.csv")
    with path.open() as f:
        back = list(csv.DictReader(f))
    assert (
        list(back[0])
        == COLUMNS
        == [
            "method",
            "trace",
            "lat_ms",
            "quantity",
            "mean_method",
            "mean_baseline",
            "t",
            "p",
            "n_method",
            "n_baseline",
        ]
    )
    for r, b in zip(rows, back, strict=True):
        assert (b["method"], b["trace"], int(b["lat_ms"]), b["quantity"]) == (r.method, r.trace, r.lat_ms, r.quantity)
        assert (float(b["t"]), float(b["p"]), float(b["mean_method"])) == (r.t, r.p, r.mean_method)
        assert (int(b["n_method"]), int(b["n_baseline"])) == (30, 30)


@pytest.mark.parametrize(("p", "mark"), [(1e-5, "***"), (0.005, "**"), (0.02, "*"), (0.2, "n.s."), (float("nan"), "-")])
def test_significance_marks(p: float, mark: str) -> None:
    assert significance_mark(p) == mark
