"""The Kalman covariance recursion of a Singer model measured in its first state, shared by three axes.

The three axes of a position (or of a rotation vector) are modelled as independent, identical Singer processes
(:mod:`predictor.singer_model`) with the same isotropic measurement noise, so their 3x3 error covariances are
equal and one recursion serves all three: the Kalman gain is the same 3-vector for x, y and z. That keeps one
online step to a few dozen float operations.

State per axis ``[s, s', s'']`` (value, rate, acceleration); measurement ``z = s + noise``, ``noise ~ N(0,
measurement_std**2)``. Covariance stored as its upper triangle ``(P00, P01, P02, P11, P12, P22)``."""

from __future__ import annotations

from dataclasses import dataclass

from predictor.singer_model import SingerModel

#: distinct time steps remembered before the memo starts over
_MEMO_SIZE = 4096
#: Q is computed for the time step rounded to this many decimals of a second (10 us)
_Q_KEY_DIGITS = 5


def q_key(dt_s: float) -> float:
    """The time step (s) at which Q is computed and memoised for a step of ``dt_s``: rounded to 10 us."""
    return round(dt_s, _Q_KEY_DIGITS)


@dataclass
class SingerCovariance:
    """Error covariance of one axis (all three share it) and the recursion that moves it.

    Attributes:
        model: the motion model (acceleration time constant, jerk noise density).
        measurement_var: variance of one measurement of the value (units^2).
        rate_var0: prior variance of the rate after a reset ((units/s)^2).
        accel_var0: prior variance of the acceleration after a reset ((units/s^2)^2).
    """

    model: SingerModel
    measurement_var: float
    rate_var0: float
    accel_var0: float

    def __post_init__(self) -> None:
        # memos per time step (recorded and live time steps repeat: clocks tick in whole units): F by the exact
        # step, Q (a noise model, 6 quadrature nodes) by the step rounded to 10 microseconds
        self._transitions: dict[float, tuple[float, float, float, float, float]] = {}
        self._noises: dict[float, tuple[float, float, float, float, float, float]] = {}
        self.reset()

    def reset(self) -> None:
        """The prior after the first measurement: value known to the measurement noise, rate and acceleration
        unknown (their prior variances), uncorrelated."""
        self.p00 = self.measurement_var
        self.p01 = 0.0
        self.p02 = 0.0
        self.p11 = self.rate_var0
        self.p12 = 0.0
        self.p22 = self.accel_var0

    def predict(self, dt_s: float, dt_key: float | None = None) -> tuple[float, float, float, float, float]:
        """Propagate P by ``dt_s`` seconds (P <- F P F^T + Q).

        ``dt_key``: ``dt_s`` rounded as :func:`q_key` does, where the caller has it already (several recursions
        step by the same dt). Returns F's entries ``(F01, F02, F11, F12, F22)`` for moving the mean."""
        f = self._transitions.get(dt_s)
        if f is None:
            if len(self._transitions) >= _MEMO_SIZE:
                self._transitions.clear()
            f = self._transitions[dt_s] = self.model.transition(dt_s)
        if dt_key is None:
            dt_key = q_key(dt_s)
        q = self._noises.get(dt_key)
        if q is None:
            if len(self._noises) >= _MEMO_SIZE:
                self._noises.clear()
            q = self._noises[dt_key] = self.model.process_noise(dt_key)
        q00, q01, q02, q11, q12, q22 = q
        f01, f02, f11, f12, f22 = f
        p00, p01, p02, p11, p12, p22 = self.p00, self.p01, self.p02, self.p11, self.p12, self.p22
        # F P (the entries needed below)
        a00 = p00 + f01 * p01 + f02 * p02
        a01 = p01 + f01 * p11 + f02 * p12
        a02 = p02 + f01 * p12 + f02 * p22
        a11 = f11 * p11 + f12 * p12
        a12 = f11 * p12 + f12 * p22
        a22 = f22 * p22
        # (F P) F^T + Q
        self.p00 = a00 + f01 * a01 + f02 * a02 + q00
        self.p01 = f11 * a01 + f12 * a02 + q01
        self.p02 = f22 * a02 + q02
        self.p11 = f11 * a11 + f12 * a12 + q11
        self.p12 = f22 * a12 + q12
        self.p22 = f22 * a22 + q22
        return f

    def update(self) -> tuple[float, float, float]:
        """Measurement update of P; returns the Kalman gain ``(K0, K1, K2)`` shared by the three axes."""
        s = self.p00 + self.measurement_var
        k0 = self.p00 / s
        k1 = self.p01 / s
        k2 = self.p02 / s
        p00, p01, p02 = self.p00, self.p01, self.p02
        self.p00 = p00 - k0 * p00
        self.p01 = p01 - k0 * p01
        self.p02 = p02 - k0 * p02
        self.p11 = self.p11 - k1 * p01
        self.p12 = self.p12 - k1 * p02
        self.p22 = self.p22 - k2 * p02
        return k0, k1, k2
