"""The damped Singer model's discretisation (predictor/singer_model.py) against scipy: F = expm(A dt) and
Q = jerk_psd * integral of expm(A u) e3 e3^T expm(A u)^T du (adaptive quadrature)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm

from predictor.singer_model import SingerModel


def generator(velocity_tau_s: float, accel_tau_s: float) -> np.ndarray:
    b = 0.0 if math.isinf(velocity_tau_s) else 1.0 / velocity_tau_s
    c = 0.0 if math.isinf(accel_tau_s) else 1.0 / accel_tau_s
    return np.array([[0.0, 1.0, 0.0], [0.0, -b, 1.0], [0.0, 0.0, -c]])


def reference(velocity_tau_s: float, accel_tau_s: float, psd: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    a = generator(velocity_tau_s, accel_tau_s)
    f = expm(a * dt)

    def outer(u: float) -> np.ndarray:
        col = expm(a * u)[:, 2]
        return np.outer(col, col)

    q = psd * quad_vec(outer, 0.0, dt, epsabs=0.0, epsrel=1e-11, norm="max")[0]
    return f, q


@pytest.mark.parametrize("velocity_tau_s", [math.inf, 0.1, 0.0300001])
@pytest.mark.parametrize("accel_tau_s", [0.01, 0.03, 0.3, math.inf])
@pytest.mark.parametrize("dt", [0.001, 0.0165, 0.2])
def test_discretisation_matches_the_matrix_exponential(velocity_tau_s, accel_tau_s, dt):
    model = SingerModel(accel_tau_s, 7.0, velocity_tau_s)
    f_ref, q_ref = reference(velocity_tau_s, accel_tau_s, 7.0, dt)
    f01, f02, f11, f12, f22 = model.transition(dt)
    f = np.array([[1.0, f01, f02], [0.0, f11, f12], [0.0, 0.0, f22]])
    np.testing.assert_allclose(f, f_ref, rtol=1e-9, atol=1e-15)
    q00, q01, q02, q11, q12, q22 = model.process_noise(dt)
    q = np.array([[q00, q01, q02], [q01, q11, q12], [q02, q12, q22]])
    # relative to each row's largest entry (off-diagonal entries can be near zero)
    assert np.max(np.abs(q - q_ref) / np.abs(q_ref).max(axis=1, keepdims=True)) < 1e-8


def test_undamped_displacement_is_exact_for_constant_velocity_and_damped_relaxes():
    undamped = SingerModel(0.03, 1.0)
    assert undamped.displacement_weights(0.06)[0] == pytest.approx(0.06, rel=1e-15)
    damped = SingerModel(0.03, 1.0, velocity_tau_s=0.2)
    # v * tau * (1 - exp(-h / tau))
    assert damped.displacement_weights(0.06)[0] == pytest.approx(0.2 * (1 - math.exp(-0.3)), rel=1e-12)


def test_bad_parameters_are_refused_with_the_name():
    with pytest.raises(ValueError, match="accel_tau_s"):
        SingerModel(0.0, 1.0)
    with pytest.raises(ValueError, match="velocity_tau_s"):
        SingerModel(0.1, 1.0, -1.0)
    with pytest.raises(ValueError, match="jerk_psd"):
        SingerModel(0.1, math.nan)
