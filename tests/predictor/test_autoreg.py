"""AutoReg: the fit against statsmodels, folded iteration against the reference's loop, online = batch."""

from __future__ import annotations

import numpy as np
import pytest

from predictor.autoreg import (
    AutoRegPredictor,
    fit_autoreg,
    iterate_reference,
    iterated_weights,
)
from predictor.kalman_paper import to_components
from predictor.registry import make_predictor
from predictor.resample import resample_paper
from predictor.traces.loader import load_trace


@pytest.fixture(scope="module")
def train(hololens_dir):
    return resample_paper(load_trace(hololens_dir / "3.csv"))


@pytest.fixture(scope="module")
def model(train):
    return fit_autoreg(train)


def test_fit_equals_statsmodels(train, model):
    from statsmodels.tsa.ar_model import AutoReg

    z = to_components(train.position_m, train.orientation_xyzw)
    for i in range(7):
        params = AutoReg(z[:, i], lags=40, trend="c").fit().params
        np.testing.assert_allclose(model.params[i], params, rtol=1e-7, atol=1e-9 * np.abs(params).max())
    assert model.step_s == pytest.approx(0.005)
    assert model.trained_on == "3"


def test_folded_iteration_equals_reference_loop(train, model):
    z = to_components(train.position_m, train.orientation_xyzw)
    const, weights = iterated_weights(model.params, 20)
    for start in (0, 5000, 11000):
        window = z[start : start + 40]
        for c in range(7):
            ref = iterate_reference(model.params[c], window[:, c], 20)
            fast = const[c] + weights[c] @ window[:, c]
            np.testing.assert_allclose(fast, ref, rtol=1e-9, atol=1e-12)


def test_batch_on_even_trace_is_the_paper_procedure(train, model):
    pred = AutoRegPredictor(model)
    trace = train.slice(0, 400)
    pos, quat = pred.predict_trace(trace, 0.06)
    assert np.isnan(pos[:39]).all()
    z = to_components(trace.position_m, trace.orientation_xyzw)
    for j in (39, 200, 399):
        ref = [iterate_reference(model.params[c], z[j - 39 : j + 1, c], 12)[-1] for c in range(7)]
        np.testing.assert_allclose(np.r_[pos[j], quat[j, 3], quat[j, :3]], ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("lat_s", [0.06, 0.0371])
def test_online_class_equals_batch_on_uneven_samples(hololens_dir, model, lat_s):
    raw = load_trace(hololens_dir / "8.csv").slice(2000, 2300)
    batch_pos, batch_q = AutoRegPredictor(model).predict_trace(raw, lat_s)
    online = AutoRegPredictor(model)
    for k in range(len(raw)):
        online.update(raw.t_s[k], raw.position_m[k], raw.orientation_xyzw[k])
        pose = online.predict(raw.t_s[k] + lat_s)
        np.testing.assert_allclose(pose.position_m, batch_pos[k], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(pose.orientation_xyzw, batch_q[k] / np.linalg.norm(batch_q[k]), atol=1e-12)
    assert len(online._times) < 20  # it keeps only the samples its 195 ms window needs


def test_needs_training_data(hololens_dir):
    with pytest.raises(ValueError, match="autoreg needs training data: pass train_trace=PATH"):
        make_predictor("autoreg")
    pred = make_predictor("autoreg", train_trace=hololens_dir / "3.csv")
    assert pred.model.trained_on == "3"


def test_refuses_uneven_training(hololens_dir):
    with pytest.raises(ValueError, match="not evenly spaced"):
        fit_autoreg(load_trace(hololens_dir / "3.csv"))
