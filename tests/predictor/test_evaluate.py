"""evaluate(): inputs, options and what it returns."""

from __future__ import annotations

import numpy as np
import pytest

from predictor.evaluation.evaluate import evaluate, summary_rows
from predictor.traces.loader import load_trace


def test_step_and_length_options(hololens_dir):
    result = evaluate(str(hololens_dir / "5.csv"), ["baseline"], [20, 40], step_ms=10, n_samples=3000, progress=False)
    prepared = result.prepared["5"]
    assert len(prepared) == 3000
    np.testing.assert_allclose(np.diff(prepared.t_s), 0.01)
    # 20 ms at 10 ms steps is 2 samples ahead
    assert len(result.errors[0].pos_err_m) == 3000 - 2
    with pytest.raises(ValueError, match="not positive whole multiples of the 10 ms step"):
        evaluate(hololens_dir / "5.csv", ["baseline"], [25], step_ms=10, progress=False)


def test_autoreg_training_fallback_and_choice(hololens_dir):
    with pytest.warns(UserWarning, match="no trace named '3'"):
        result = evaluate([hololens_dir / "5.csv"], ["autoreg"], [20], n_samples=2000, progress=False)
    assert result.autoreg_trained_on == "5"
    result = evaluate(
        [hololens_dir / "5.csv"],
        ["autoreg"],
        [20],
        n_samples=2000,
        progress=False,
        autoreg_train=hololens_dir / "6.csv",
    )
    assert result.autoreg_trained_on == "6"


def test_duplicate_names_and_summary(hololens_dir):
    trace = load_trace(hololens_dir / "5.csv")
    with pytest.raises(ValueError, match="two traces are named '5'"):
        evaluate([trace, hololens_dir / "5.csv"], ["baseline"], [20], progress=False)
    result = evaluate([trace], ["baseline", "kalman-paper"], [20], n_samples=2000, progress=False)
    rows = summary_rows(result)
    assert [(r["method"], r["n_traces"], r["n_scored"]) for r in rows] == [
        ("baseline", 1, 1996),
        ("kalman-paper", 1, 1996),
    ]
