"""The online measurement-noise adaptation of ``kalman`` (predictor/noise_adaptation.py): it steers the lag-1
correlation of each group's innovations to its target, so noisier (or coarser) measurements get a larger noise;
a gap keeps what was learnt, a new session starts from the prior."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from predictor.kalman import KalmanParams, KalmanPredictor
from predictor.noise_adaptation import NoiseAdaptation

RATE_HZ = 72.0


def head(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A slowly turning, walking head (m, unit quaternions scalar last)."""
    p = np.stack([0.3 * np.sin(0.5 * t), 1.6 + 0.01 * np.sin(4.0 * t), 0.2 * np.cos(0.4 * t)], 1)
    rv = np.stack([0.15 * np.sin(1.1 * t), 0.8 * np.sin(0.6 * t) + 0.2 * np.sin(1.7 * t), 0.05 * np.sin(1.5 * t)], 1)
    return p, Rotation.from_rotvec(rv).as_quat()


def run(p: np.ndarray, q: np.ndarray, t: np.ndarray, params: KalmanParams | None = None) -> KalmanPredictor:
    kalman = KalmanPredictor(params)
    for k in range(len(t)):
        kalman.update(t[k], p[k], q[k])
    return kalman


def rot_std(kalman: KalmanPredictor) -> tuple[float, float]:
    """The adapted orientation noise (rad) of the horizontal and vertical groups."""
    return math.sqrt(kalman._covs[2].measurement_var), math.sqrt(kalman._covs[3].measurement_var)


def test_noisier_measurements_get_a_larger_noise_and_the_innovations_reach_their_target():
    t = np.arange(0, 30.0, 1 / RATE_HZ)
    p, q = head(t)
    rng = np.random.default_rng(1)
    prior = KalmanParams().rot_horizontal.measurement_std
    target = KalmanParams().rot_noise
    stds = []
    for sigma in (0.0, 1e-4, 3e-4, 1e-3):
        noisy = (Rotation.from_rotvec(rng.normal(0, sigma, (len(t), 3))) * Rotation.from_quat(q)).as_quat()
        kalman = KalmanPredictor()
        tracker = kalman._noise[1]
        ratios = []
        for k in range(len(t)):
            kalman.update(t[k], p[k], noisy[k])
            if t[k] > 10.0:
                ratios.append((tracker.c1h / tracker.c0h, tracker.c1v / tracker.c0v))
        stds.append(rot_std(kalman))
        if sigma in (1e-4, 3e-4):  # away from the bounds: over the last 20 s the correlation is where it is steered
            mean_h, mean_v = np.mean(ratios, axis=0)
            assert mean_h == pytest.approx(target.target_horizontal, abs=0.05)
            assert mean_v == pytest.approx(target.target_vertical, abs=0.05)
    for group in (0, 1):
        series = [s[group] for s in stds]
        assert series == sorted(series), series
    assert stds[0] == (prior, prior)  # noise-free: the prior, which is the floor
    assert stds[-1][0] > 10 * prior and stds[-1][1] > 10 * prior


def test_measurements_rounded_like_the_quest_recordings_are_smoothed_more():
    """EyeNavGS rounds every quaternion component to 3 decimals (and positions to 1 mm x Scale): the orientation
    filter finds a noise several times its prior, and predicts better 56 ms ahead with it than with the prior
    fixed."""
    t = np.arange(0, 30.0, 1 / RATE_HZ)
    p, q = head(t)
    rounded_q, rounded_p = np.round(q, 3), np.round(p, 3)
    clean = run(p, q, t)
    coarse = run(rounded_p, rounded_q, t)
    prior = KalmanParams().rot_horizontal.measurement_std
    assert min(rot_std(coarse)) > 5 * prior
    assert max(rot_std(coarse)) > 3 * max(rot_std(clean))
    # and the adapted filter predicts the rounded motion 60 ms ahead better than the one with the noise fixed
    trace = type("T", (), {"t_s": t, "position_m": rounded_p, "orientation_xyzw": rounded_q})
    ahead = 4  # samples: 56 ms
    truth = Rotation.from_quat(q[ahead:])
    errors = []
    for params in (KalmanParams(), KalmanParams(rot_noise=None, pos_noise=None)):
        _, pred = KalmanPredictor(params).predict_trace(trace, ahead / RATE_HZ)
        err = (truth.inv() * Rotation.from_quat(pred[:-ahead])).magnitude()
        errors.append(float(np.mean(err[int(5 * RATE_HZ) :])))  # after 5 s of adaptation
    assert errors[0] < 0.8 * errors[1], errors


def test_a_gap_keeps_the_learnt_noise_and_a_reset_returns_to_the_prior():
    t = np.arange(0, 10.0, 1 / RATE_HZ)
    p, q = head(t)
    kalman = run(np.round(p, 3), np.round(q, 3), t)
    learnt = rot_std(kalman)
    prior = KalmanParams().rot_horizontal.measurement_std
    assert learnt[0] > 3 * prior
    kalman.update(t[-1] + 1.0, p[-1], q[-1])  # a gap over gap_reset_s: the filter restarts
    assert rot_std(kalman) == learnt
    kalman.reset()
    assert rot_std(kalman) == (prior, KalmanParams().rot_vertical.measurement_std)


def test_fixed_noise_when_switched_off():
    t = np.arange(0, 5.0, 1 / RATE_HZ)
    p, q = head(t)
    kalman = run(np.round(p, 3), np.round(q, 3), t, KalmanParams(pos_noise=None, rot_noise=None))
    prior = KalmanParams()
    assert rot_std(kalman) == (prior.rot_horizontal.measurement_std, prior.rot_vertical.measurement_std)
    assert math.sqrt(kalman._covs[0].measurement_var) == prior.pos_horizontal.measurement_std


def test_the_noise_stays_within_its_bounds():
    t = np.arange(0, 20.0, 1 / RATE_HZ)
    p, q = head(t)
    rng = np.random.default_rng(2)
    wild = (Rotation.from_rotvec(rng.normal(0, 0.2, (len(t), 3))) * Rotation.from_quat(q)).as_quat()
    cfg = KalmanParams().rot_noise
    kalman = run(p, wild, t)
    prior = KalmanParams().rot_horizontal.measurement_std
    assert max(rot_std(kalman)) <= prior * cfg.max_factor * (1 + 1e-12)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"target_horizontal": 1.0, "target_vertical": 0.0}, "target_horizontal must be a correlation"),
        ({"target_horizontal": 0.0, "target_vertical": math.nan}, "target_vertical must be a correlation"),
        ({"target_horizontal": 0.0, "target_vertical": 0.0, "window_s": 0.0}, "window_s must be a finite number"),
        ({"target_horizontal": 0.0, "target_vertical": 0.0, "min_factor": 2.0}, "min_factor 2.0 <= 1"),
    ],
)
def test_bad_settings_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        NoiseAdaptation(**kwargs)


def test_the_live_servers_kalman_adapts_and_each_session_starts_from_the_prior():
    """The server builds one predictor per session with predictor.registry.make_predictor (its default name is
    ``kalman``); that predictor carries the adaptation, and a new one starts from the fitted noise."""
    from predictor.registry import DEFAULT_ONLINE, make_predictor

    assert DEFAULT_ONLINE == "kalman"
    first = make_predictor(DEFAULT_ONLINE)
    assert first.params.rot_noise is not None and first.params.pos_noise is not None
    t = np.arange(0, 10.0, 1 / RATE_HZ)
    p, q = head(t)
    for k in range(len(t)):
        first.update(t[k], np.round(p[k], 3), np.round(q[k], 3))
    prior = KalmanParams().rot_horizontal.measurement_std
    assert rot_std(first)[0] > 3 * prior
    assert rot_std(make_predictor(DEFAULT_ONLINE))[0] == prior
