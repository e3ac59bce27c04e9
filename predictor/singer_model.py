"""A damped Singer motion model for one coordinate: value, rate and a mean-reverting acceleration.

Continuous time, per axis (Singer 1970, "Estimating optimal tracking filter performance for manned maneuvering
targets", with an optional Ornstein-Uhlenbeck damping of the rate):

    ds/dt = v,   dv/dt = -v / velocity_tau_s + a,   da/dt = -a / accel_tau_s + w(t),
    E[w(t) w(t')] = jerk_psd * delta(t - t')

``a`` is an Ornstein-Uhlenbeck acceleration with time constant ``accel_tau_s`` (seconds) driven by white jerk of
power spectral density ``jerk_psd`` (units^2 / s^5: m^2/s^5 for position, rad^2/s^5 for orientation).
``velocity_tau_s`` lets the rate relax to zero (head movements start and stop: a turn rarely keeps its speed for
long); ``velocity_tau_s = inf`` is the undamped Singer model, under which a motion at constant velocity is a fixed
point and is extrapolated exactly. ``accel_tau_s = inf`` is the constant-acceleration (white jerk) model.

Over a step of ``dt`` seconds, with ``b = 1/velocity_tau_s`` and ``c = 1/accel_tau_s``, the exact discretisation is
``x' = F x + noise`` with

    F = [[1, dt phi1(b dt), F02], [0, e^(-b dt), F12], [0, 0, e^(-c dt)]],
    F12 = (e^(-b dt) - e^(-c dt)) / (c - b),   F02 = integral_0^dt F12(u) du,
    Q = jerk_psd * integral_0^dt f(u) f(u)^T du,   f(u) = (F02(u), F12(u), F22(u)) (F's last column at u),

where ``phi1(x) = (1 - e^-x) / x``. F is evaluated in closed form with expm1-based functions that stay exact as
``b, c -> 0`` (the series limits are used near zero); Q by Gauss-Legendre quadrature of its smooth integrand on
panels no longer than one decay length (relative error < 1e-9 here, checked against scipy's Van Loan matrix
exponential in the tests). Plain float arithmetic (no numpy): it runs once per measurement in the live path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

# 6-point Gauss-Legendre nodes and weights on [0, 1]
_GL_X = (
    0.033765242898423986,
    0.16939530676686776,
    0.38069040695840156,
    0.6193095930415985,
    0.8306046932331322,
    0.966234757101576,
)
_GL_W = (
    0.08566224618958517,
    0.1803807865240693,
    0.23395696728634552,
    0.23395696728634552,
    0.1803807865240693,
    0.08566224618958517,
)
#: Q's quadrature panels are at most this many decay lengths (c dt or b dt) long
_PANEL_DECAYS = 0.5


def _phi1(x: float) -> float:
    """(1 - e^-x) / x, exact as x -> 0 (limit 1)."""
    if abs(x) < 1e-5:
        return 1.0 - x / 2.0 + x * x / 6.0
    return -math.expm1(-x) / x


def _phi2(x: float) -> float:
    """(x - 1 + e^-x) / x^2, exact as x -> 0 (limit 1/2)."""
    if abs(x) < 1e-3:
        return 0.5 - x / 6.0 + x * x / 24.0 - x**3 / 120.0
    return (x + math.expm1(-x)) / (x * x)


def _phi2_prime(x: float) -> float:
    """d/dx phi2(x)."""
    if abs(x) < 1e-3:
        return -1.0 / 6.0 + x / 12.0 - x * x / 40.0
    e = math.exp(-x)
    return (1.0 - e) / (x * x) - 2.0 * (x - 1.0 + e) / x**3


@dataclass(frozen=True)
class SingerModel:
    """Damped Singer model parameters for one coordinate (shared by the three axes of a 3-vector).

    Attributes:
        accel_tau_s: acceleration time constant in seconds (``math.inf``: constant-acceleration model).
        jerk_psd: power spectral density of the white jerk driving the acceleration (units^2 / s^5).
        velocity_tau_s: rate damping time constant in seconds (``math.inf``: undamped, the classic Singer model).
    """

    accel_tau_s: float
    jerk_psd: float
    velocity_tau_s: float = math.inf
    _b: float = field(init=False, repr=False, compare=False)
    _c: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("accel_tau_s", "velocity_tau_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and value > 0):
                raise ValueError(f"SingerModel.{name} must be > 0 seconds (or inf), got {value!r}")
        if not (isinstance(self.jerk_psd, int | float) and self.jerk_psd >= 0 and math.isfinite(self.jerk_psd)):
            raise ValueError(f"SingerModel.jerk_psd must be finite and >= 0, got {self.jerk_psd!r}")
        object.__setattr__(self, "_b", 0.0 if math.isinf(self.velocity_tau_s) else 1.0 / self.velocity_tau_s)
        object.__setattr__(self, "_c", 0.0 if math.isinf(self.accel_tau_s) else 1.0 / self.accel_tau_s)

    def transition(self, dt_s: float) -> tuple[float, float, float, float, float]:
        """F over ``dt_s`` as ``(F01, F02, F11, F12, F22)`` (F00 = 1; the entries below the diagonal are 0)."""
        b, c, t = self._b, self._c, dt_s
        eb = math.exp(-b * t)
        ec = math.exp(-c * t)
        f01, f02 = self.displacement_weights(t)
        if abs((c - b) * t) > 1e-4:
            f12 = (eb - ec) / (c - b)
        else:
            m = 0.5 * (b + c)
            f12 = t * math.exp(-m * t)
        return f01, f02, eb, f12, ec

    def _column(self, u: float) -> tuple[float, float, float]:
        """F's last column at ``u`` seconds: the response of (value, rate, accel) to a unit acceleration."""
        _f01, f02, _f11, f12, f22 = self.transition(u)
        return f02, f12, f22

    def process_noise(self, dt_s: float) -> tuple[float, float, float, float, float, float]:
        """Q over ``dt_s``, upper triangle ``(Q00, Q01, Q02, Q11, Q12, Q22)``."""
        decays = max(self._b, self._c) * dt_s
        panels = max(1, math.ceil(decays / _PANEL_DECAYS))
        h = dt_s / panels
        q00 = q01 = q02 = q11 = q12 = q22 = 0.0
        for p in range(panels):
            start = p * h
            for x, w in zip(_GL_X, _GL_W, strict=True):
                f0, f1, f2 = self._column(start + x * h)
                q00 += w * f0 * f0
                q01 += w * f0 * f1
                q02 += w * f0 * f2
                q11 += w * f1 * f1
                q12 += w * f1 * f2
                q22 += w * f2 * f2
        s = self.jerk_psd * h
        return s * q00, s * q01, s * q02, s * q11, s * q12, s * q22

    def displacement_weights(self, horizon_s: float) -> tuple[float, float]:
        """``(w_v, w_a)``: the expected change of the value after ``horizon_s`` is ``w_v * rate + w_a * accel``
        (F01 and F02 of :meth:`transition`, which builds on this)."""
        b, c, t = self._b, self._c, horizon_s
        f01 = t * _phi1(b * t)
        if abs((c - b) * t) > 1e-4:
            # F02 = t^2 (c phi2(c t) - b phi2(b t)) / (c - b)
            return f01, t * t * (c * _phi2(c * t) - b * _phi2(b * t)) / (c - b)
        m = 0.5 * (b + c)
        return f01, t * t * (_phi2(m * t) + m * t * _phi2_prime(m * t))
