"""The predictor registry the server and `vvcast eval` use."""

from __future__ import annotations

import numpy as np
import pytest

from predictor.base import Predictor
from predictor.registry import DEFAULT_ONLINE, PREDICTORS, available_predictors, make_predictor


def test_names():
    assert {"baseline", "kalman-paper", "autoreg", "cv", "kalman"} <= set(available_predictors())
    assert DEFAULT_ONLINE == "kalman"
    assert PREDICTORS["cv"] == "predictor.cv:ConstantVelocityPredictor"


def test_unknown_name_lists_valid_ones():
    with pytest.raises(ValueError, match="unknown predictor 'nope'; choose from baseline, kalman-paper"):
        make_predictor("nope")


@pytest.mark.parametrize("name", ["baseline", "kalman-paper"])
def test_every_predictor_is_online_and_returns_unit_quaternions(name):
    pred = make_predictor(name)
    assert isinstance(pred, Predictor)
    q = np.array([0.1, 0.2, 0.3, 0.9])
    q /= np.linalg.norm(q)
    for k in range(5):
        pred.update(k * 0.016, np.array([k * 0.01, 0, 0]), q * (1 + 1e-4 * k))
    pose = pred.predict(0.064 + 0.05)
    assert np.linalg.norm(pose.orientation_xyzw) == pytest.approx(1.0)
    pred.reset()
    with pytest.raises(RuntimeError):
        pred.predict(1.0)


def test_out_of_order_measurements_are_refused_and_repeats_tolerated(hololens_dir):
    q = np.array([0.0, 0.0, 0.0, 1.0])
    for pred in (make_predictor("kalman-paper"), make_predictor("autoreg", train_trace=hololens_dir / "3.csv")):
        for k in range(20):
            pred.update(k * 0.016, np.array([k * 0.01, 0, 0]), q)
        pred.update(19 * 0.016, np.array([0.2, 0, 0]), q)  # the same time again
        assert np.all(np.isfinite(pred.predict(19 * 0.016 + 0.05).position_m))
        assert np.all(np.isfinite(pred.predict(19 * 0.016 - 0.001).position_m))
        with pytest.raises(ValueError, match="older than the last one"):
            pred.update(0.1, np.zeros(3), q)
