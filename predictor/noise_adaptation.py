"""Online estimate of a Kalman filter's measurement noise from its own innovations.

A filter whose measurement noise ``R`` is too small for the data follows the noise: each correction overshoots and
the next innovation comes back with the opposite sign, so consecutive innovations are negatively correlated. With
``R`` too large the filter lags and they are positively correlated; a filter matched to its data has white
innovations (Mehra 1970, "On the identification of variances and adaptive Kalman filtering"). So each group of axes
(vertical, horizontal) keeps exponentially weighted moments of its innovations ``r_k``,

    c0 <- c0 + a (sum_axes (r_k^2 + r_(k-1)^2) / 2 - c0),   c1 <- c1 + a (sum_axes r_k r_(k-1) - c1),
    a = min(1, dt / window_s),

(``c1 / c0`` is then a correlation, within [-1, 1] from the first step on) and moves its measurement variance towards
the lag-1 correlation ``target``:

    R <- R exp(rate_per_s dt (target - c1 / c0)),   R within [R0 min_factor^2, R0 max_factor^2],

starting from the fitted ``R0`` (``AxisModel.measurement_std``). Everything is per second, not per sample, so it
carries over between sample rates. The target is not 0: the motion model is not exact, and what is best for
predicting 20-100 ms ahead is not exactly white one-step innovations; it is fitted (benchmarks/fit_adaptive_kalman.py).

Why: a HoloLens 2 reports poses with little noise, a Meta Quest Pro as recorded by EyeNavGS rounds every quaternion
component to 0.001 (noise correlated while the head moves slowly), and the runtime's own prediction makes its poses
smoother or rougher than the filter expects. One fixed ``R`` cannot suit both
(docs/predictors.md); each session finds its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from predictor.singer_covariance import SingerCovariance


@dataclass(frozen=True)
class NoiseAdaptation:
    """How one filter (position or orientation) adapts its measurement noise online.

    Attributes:
        target_horizontal, target_vertical: lag-1 correlation of the innovations (dimensionless, in (-1, 1)) that
            the horizontal (x, z) and vertical (y) groups steer to.
        window_s: time constant of the innovation moments (s).
        rate_per_s: how fast log(R) follows the correlation error (1/s).
        min_factor, max_factor: the noise standard deviation stays within these multiples of the fitted prior. The
            default floor is the prior itself: the prior is what a clean headset (the HoloLens) needs, the adaptation
            is for noisier or coarser ones, and samples whose errors are correlated by construction (the paper's
            resampled protocol interpolates 60 Hz samples to 5 ms) cannot talk it below that.
    """

    target_horizontal: float
    target_vertical: float
    window_s: float = 1.0
    rate_per_s: float = 3.0
    min_factor: float = 1.0
    max_factor: float = 100.0

    def __post_init__(self) -> None:
        for name in ("target_horizontal", "target_vertical"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and -1.0 < value < 1.0):
                raise ValueError(f"NoiseAdaptation.{name} must be a correlation in (-1, 1), got {value!r}")
        for name in ("window_s", "rate_per_s", "min_factor", "max_factor"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and value > 0 and math.isfinite(value)):
                raise ValueError(f"NoiseAdaptation.{name} must be a finite number > 0, got {value!r}")
        if not self.min_factor <= 1.0 <= self.max_factor:
            raise ValueError(
                f"NoiseAdaptation: min_factor {self.min_factor} <= 1 <= max_factor {self.max_factor} must hold "
                "(the fitted noise is the starting point)"
            )


class InnovationNoiseTracker:
    """The online state of :class:`NoiseAdaptation` for one filter: two groups of axes, each with its
    :class:`~predictor.singer_covariance.SingerCovariance`, whose ``measurement_var`` it sets.

    ``vertical_axis`` is the index (0-2) of the vertical axis; the other two are the horizontal group. Call
    :meth:`step` after every measurement update with that update's innovation, :meth:`restart` after a reset of the
    filter (the previous innovation no longer follows on), :meth:`reset` for a new session (back to the prior)."""

    __slots__ = ("cfg", "h", "v", "h0", "v0", "c0h", "c1h", "c0v", "c1v", "prev", "bounds", "_i", "_j", "_k", "_consts")

    def __init__(
        self, cfg: NoiseAdaptation, horizontal: SingerCovariance, vertical: SingerCovariance, vertical_axis: int
    ) -> None:
        self.cfg = cfg
        self.h, self.v = horizontal, vertical
        self._i, self._j = (k for k in range(3) if k != vertical_axis)
        self._k = vertical_axis
        self._consts = (1.0 / cfg.window_s, cfg.rate_per_s, cfg.target_horizontal, cfg.target_vertical)
        self.h0, self.v0 = horizontal.measurement_var, vertical.measurement_var
        lo, hi = cfg.min_factor**2, cfg.max_factor**2
        self.bounds = (self.h0 * lo, self.h0 * hi, self.v0 * lo, self.v0 * hi)
        self.reset()

    def reset(self) -> None:
        """A new session: the fitted noise again, no innovation history."""
        self.h.measurement_var, self.v.measurement_var = self.h0, self.v0
        self.c0h = self.c1h = self.c0v = self.c1v = 0.0
        self.prev: tuple[float, float, float] | None = None

    def restart(self) -> None:
        """The filter was reset (a gap or a jump): keep what was learnt about the noise, forget the last
        innovation."""
        self.prev = None

    def step(self, r: tuple[float, float, float] | list[float], dt: float) -> None:
        """Take one measurement update's innovation ``r`` (3 axes, the filter's units; kept, so not to be changed
        afterwards), ``dt`` seconds after the previous one."""
        prev = self.prev
        self.prev = r
        if prev is None:
            return
        inv_window, rate, target_h, target_v = self._consts
        a = dt * inv_window
        if a > 1.0:
            a = 1.0
        g = rate * dt
        i, j, k = self._i, self._j, self._k
        ri, rj, pi, pj = r[i], r[j], prev[i], prev[j]
        c0 = self.c0h = self.c0h + a * (0.5 * (ri * ri + rj * rj + pi * pi + pj * pj) - self.c0h)
        c1 = self.c1h = self.c1h + a * (ri * pi + rj * pj - self.c1h)
        lo_h, hi_h, lo_v, hi_v = self.bounds
        if c0 > 0.0:
            var = self.h.measurement_var * math.exp(g * (target_h - c1 / c0))
            self.h.measurement_var = lo_h if var < lo_h else hi_h if var > hi_h else var
        rv, pv = r[k], prev[k]
        c0 = self.c0v = self.c0v + a * (0.5 * (rv * rv + pv * pv) - self.c0v)
        c1 = self.c1v = self.c1v + a * (rv * pv - self.c1v)
        if c0 > 0.0:
            var = self.v.measurement_var * math.exp(g * (target_v - c1 / c0))
            self.v.measurement_var = lo_v if var < lo_v else hi_v if var > hi_v else var
