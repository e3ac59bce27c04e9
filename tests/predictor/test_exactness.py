"""`vvcast eval`'s numbers on ../shared/traces/hololens equal the published code's (../shared/anchors), all
150 rows.

The anchors hold 10 significant digits; the tolerance is docs/evaluation.md's: relative 1e-9 for the real-valued
columns, or absolute 1e-9 (deg, m) where a mean of nearly zero angles meets the arccos's resolution near 1 (one
value, docs/evaluation.md), and exact for the counts. The reference's Kalman rows are named ``kalman``; ours
``kalman-paper``.
"""

from __future__ import annotations

import csv

import pytest

from predictor.evaluation.evaluate import evaluate
from predictor.evaluation.metrics import SUMMARY_COLUMNS

METHODS = ["baseline", "kalman-paper", "autoreg"]
LATS = [20, 40, 60, 80, 100]
REF_NAME = {"kalman-paper": "kalman"}


def _anchor_rows(anchors_dir, metric):
    path = anchors_dir / f"pred6dof_reference_{metric}_metric_traces1-10.csv"
    with path.open() as fh:
        return {(r["method"], r["trace"], int(r["lat_ms"])): r for r in csv.DictReader(fh)}


@pytest.mark.parametrize("metric", ["paper", "geodesic"])
def test_results_equal_reference(hololens_dir, anchors_dir, metric):
    reference = _anchor_rows(anchors_dir, metric)
    result = evaluate([hololens_dir], METHODS, LATS, metric=metric, progress=False)
    assert len(result.rows) == 150
    assert result.autoreg_trained_on == "3"
    seen = set()
    for row in result.rows:
        key = (REF_NAME.get(row["method"], row["method"]), row["trace"], row["lat_ms"])
        ref = reference[key]
        seen.add(key)
        for col in SUMMARY_COLUMNS:
            if col.startswith("n_"):
                assert row[col] == int(ref[col]), (key, col)
            else:
                assert row[col] == pytest.approx(float(ref[col]), rel=1e-9, abs=1e-9), (key, col)
    assert seen == set(reference)
