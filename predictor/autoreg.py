"""The paper's autoregressive predictor: one statsmodels ``AutoReg(lags=40, trend='c')`` per component.

The model is fitted on one evenly spaced trace (the paper: its trace 3 resampled to 5 ms) for each of the seven
components ``x, y, z, qw, qx, qy, qz``, and predicts ``N`` steps ahead by iterating the one-step model on its own
outputs. The iteration is linear, so the ``N``-step prediction is an affine function of the 40-sample window: this
module folds the iteration into one weight vector per step count (:func:`iterated_weights`) and applies it to every
window at once. The step-by-step iteration (:func:`iterate_reference`) is the test oracle.

On unevenly spaced samples (the online protocol and the live server) the predictor resamples the past at the
model's step, on a grid that ends exactly at the newest sample: the window for a sample at ``t_k`` holds the pose
interpolated (linear / SLERP) at ``t_k - 39 step, ..., t_k``, which uses no sample after ``t_k``. A look-ahead that
is not a whole number of steps interpolates linearly between the two neighbouring step counts. Until 40 steps of
history exist it predicts the last measurement.

Quaternions are scalar last ``(x, y, z, w)`` at this module's boundary. Each component is modelled on its own, as
the paper did, so the predictor inherits the HoloLens's sign flips (kept unchanged to reproduce the paper).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from predictor.base import Predictor
from predictor.kalman_paper import from_components, to_components
from predictor.pose import Pose
from predictor.quaternion import normalise, slerp
from predictor.traces.types import Trace

LAGS = 40


@dataclass(frozen=True)
class AutoRegModel:
    """Fitted coefficients.

    Attributes:
        params: (7, lags + 1) per component (order x, y, z, qw, qx, qy, qz): the constant, then the coefficients
            of lag 1 (the newest sample) to lag ``lags``.
        step_s: the sample step of the training trace, seconds.
        trained_on: the training trace's name.
    """

    params: np.ndarray
    step_s: float
    trained_on: str

    @property
    def lags(self) -> int:
        return self.params.shape[1] - 1


def check_even(trace: Trace, step_s: float | None = None, tol_s: float = 1e-6) -> float:
    """The trace's step in seconds; ValueError unless its samples are evenly spaced (at ``step_s`` if given)."""
    steps = np.diff(trace.t_s)
    step = float(np.median(steps)) if step_s is None else float(step_s)
    if steps.size == 0 or np.max(np.abs(steps - step)) > tol_s:
        raise ValueError(
            f"trace {trace.name!r} is not evenly spaced at {step * 1e3:g} ms; resample it first (predictor.resample)"
        )
    return step


def autoreg_design(y: np.ndarray, lags: int = LAGS) -> tuple[np.ndarray, np.ndarray]:
    """statsmodels ``AutoReg(y, lags, trend='c')``'s regression: rows ``[1, y_(t-1), ..., y_(t-lags)]`` and
    targets ``y_t`` for ``t = lags .. N-1``."""
    y = np.asarray(y, dtype=float)
    lagged = sliding_window_view(y, lags)[:-1, ::-1]
    return np.hstack([np.ones((len(lagged), 1)), lagged]), y[lags:]


def fit_autoreg(trace: Trace, lags: int = LAGS) -> AutoRegModel:
    """Fit ``AutoReg(y, lags, trend='c')`` to each component of an evenly spaced trace.

    The least-squares problem is statsmodels' own (:func:`autoreg_design`), solved with LAPACK's QR (``gelsy``)
    instead of statsmodels' SVD pseudo-inverse, which is slower and needs statsmodels' slow import;
    tests/predictor/test_autoreg.py checks the coefficients against ``statsmodels.tsa.ar_model.AutoReg``.
    """
    from scipy.linalg import lstsq

    step = check_even(trace)
    if len(trace) <= 2 * lags + 1:
        raise ValueError(f"trace {trace.name!r} has {len(trace)} samples; fitting {lags} lags needs more")
    z = to_components(trace.position_m, trace.orientation_xyzw)
    params = []
    for i in range(7):
        x, y = autoreg_design(z[:, i], lags)
        params.append(lstsq(x, y, lapack_driver="gelsy", check_finite=False)[0])
    return AutoRegModel(np.array(params), step, trace.name)


def iterated_weights(params: np.ndarray, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Fold ``n_steps`` iterations of the one-step model into affine maps of the window.

    Args:
        params: (C, lags + 1) constant and lag coefficients per component.
    Returns:
        ``(const (C, n_steps), weights (C, n_steps, lags))``: the prediction ``s + 1`` steps ahead of a window
        ``w`` (oldest first) is ``const[:, s] + weights[:, s] @ w``.
    """
    params = np.asarray(params, dtype=float)
    n_comp, lags = params.shape[0], params.shape[1] - 1
    lag_coefs = params[:, 1:][:, ::-1]  # coefficient of window position 0 (oldest) ... lags - 1 (newest)
    # affine representation of every value in the growing history: (C, lags + n_steps, 1 + lags)
    hist = np.zeros((n_comp, lags + n_steps, 1 + lags))
    hist[:, np.arange(lags), 1 + np.arange(lags)] = 1.0
    for s in range(n_steps):
        window = hist[:, s : s + lags, :]
        new = np.einsum("cl,clk->ck", lag_coefs, window)
        new[:, 0] += params[:, 0]
        hist[:, lags + s, :] = new
    out = hist[:, lags:, :]
    return out[:, :, 0], out[:, :, 1:]


def iterate_reference(params: np.ndarray, window: np.ndarray, n_steps: int) -> np.ndarray:
    """The reference's own loop: iterate the one-step model ``n_steps`` times on one component's window."""
    hist = list(np.asarray(window, dtype=float))
    lags = len(params) - 1
    for _ in range(n_steps):
        lag = hist[-lags:]
        yhat = params[0]
        for k in range(lags):
            yhat += params[k + 1] * lag[lags - k - 1]
        hist.append(yhat)
    return np.array(hist[len(window) :])


def _steps(lat_s: float, step_s: float) -> float:
    n = lat_s / step_s
    return float(round(n)) if abs(n - round(n)) < 1e-6 else n


def _predict_windows(
    model: AutoRegModel,
    windows: np.ndarray,
    lats_s: list[float],
    cache: dict[int, tuple[np.ndarray, np.ndarray]] | None = None,
) -> list[np.ndarray]:
    """Predictions ``lat`` ahead of windows (M, 7, lags) (oldest first) for each ``lat`` in ``lats_s``: (M, 7)
    each; a look-ahead between two step counts interpolates linearly between them."""
    steps = [_steps(lat, model.step_s) for lat in lats_s]
    if any(n < 0 for n in steps):
        raise ValueError(f"autoreg: cannot predict into the past (look-ahead {min(lats_s)} s)")
    n_max = max(int(np.ceil(n)) for n in steps)
    if n_max == 0:
        return [windows[:, :, -1].copy() for _ in steps]
    if cache is not None and n_max in cache:
        const, weights = cache[n_max]
    else:
        const, weights = iterated_weights(model.params, n_max)
        if cache is not None:
            cache[n_max] = (const, weights)
    needed = sorted({int(np.floor(n)) for n in steps} | {int(np.ceil(n)) for n in steps} - {0})
    cols = {k: j for j, k in enumerate(needed)}
    # (M, 7, len(needed)): one small matrix product per component
    at = np.empty((windows.shape[0], 7, len(needed)))
    for c in range(7):
        sel = [k - 1 for k in needed]
        at[:, c, :] = windows[:, c, :] @ weights[c, sel].T + const[c, sel]

    def value(k: int) -> np.ndarray:
        return windows[:, :, -1] if k == 0 else at[:, :, cols[k]]

    out = []
    for n in steps:
        lo, hi = int(np.floor(n)), int(np.ceil(n))
        out.append(value(hi) if lo == hi else (1.0 - (n - lo)) * value(lo) + (n - lo) * value(hi))
    return out


class AutoRegPredictor(Predictor):
    """The paper's AutoReg predictor, online.

    Construct it with a fitted ``model`` or a ``train_trace`` (a :class:`Trace` or a trace file path; it is
    resampled with the paper's procedure at ``step_ms`` and its first ``n_samples`` used, as the paper did). With
    neither it refuses with a ValueError: autoreg has no training data of its own, so the live server must be told
    which recording to fit it on.
    """

    name = "autoreg"

    def __init__(
        self,
        model: AutoRegModel | None = None,
        train_trace: Trace | Path | str | None = None,
        step_ms: float = 5.0,
        n_samples: int | None = 12001,
        lags: int = LAGS,
    ) -> None:
        if model is None:
            if train_trace is None:
                raise ValueError(
                    "autoreg needs training data: pass train_trace=PATH (a trace file, resampled to "
                    f"{step_ms:g} ms and fitted with AutoReg lag {lags}) or model=AutoRegModel"
                )
            from predictor.resample import resample_paper
            from predictor.traces.loader import load_trace

            trace = train_trace if isinstance(train_trace, Trace) else load_trace(train_trace)
            model = fit_autoreg(resample_paper(trace, step_ms, n_samples), lags)
        self.model = model
        self._weights: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # step count -> iterated_weights()
        self.reset()

    def reset(self) -> None:
        self._times: deque[float] = deque()
        self._values: deque[np.ndarray] = deque()

    def update(self, t_s: float, position_m: np.ndarray, orientation_xyzw: np.ndarray) -> None:
        t = float(t_s)
        z = to_components(position_m, orientation_xyzw)[0]
        if self._times and t <= self._times[-1]:
            if t < self._times[-1]:
                raise ValueError(f"autoreg: measurement at {t} s is older than the last one ({self._times[-1]} s)")
            self._values[-1] = z  # a second measurement at the same time replaces the first
            return
        self._times.append(t)
        self._values.append(z)
        span = (self.model.lags - 1) * self.model.step_s
        # keep the newest sample at or before the window's start, and everything after it
        while len(self._times) > 2 and self._times[1] <= t - span:
            self._times.popleft()
            self._values.popleft()

    def _window(self) -> np.ndarray | None:
        t_last = self._times[-1]
        span = (self.model.lags - 1) * self.model.step_s
        if self._times[0] > t_last - span + 1e-9:
            return None
        times = np.array(self._times)
        values = np.array(self._values)
        grid = t_last - self.model.step_s * np.arange(self.model.lags - 1, -1, -1)
        grid[-1] = t_last
        grid[0] = max(grid[0], times[0])
        return _interp_components(times, values, grid)

    def predict(self, t_s: float) -> Pose:
        if not self._times:
            raise RuntimeError("autoreg: predict() before any update()")
        window = self._window()
        if window is None:
            z = self._values[-1]
        else:
            lat = [max(0.0, float(t_s) - self._times[-1])]  # no look-back: the last window value
            z = _predict_windows(self.model, window.T[None], lat, self._weights)[0][0]
        pos, quat = from_components(z[None, :])
        return Pose(float(t_s), pos[0], normalise(quat[0]))

    def predict_trace(self, trace: Trace, lat_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Predictions made at every sample for ``t_k + lat_s`` (raw quaternions, xyzw); see
        :meth:`predict_trace_lats`."""
        return self.predict_trace_lats(trace, [lat_s])[0]

    def predict_trace_lats(self, trace: Trace, lats_s: list[float]) -> list[tuple[np.ndarray, np.ndarray]]:
        """For each look-ahead, the predictions made at every sample for ``t_k + lat`` (raw quaternions, xyzw).

        On a trace evenly spaced at the model's step this is the paper's procedure: the window of the 40 samples
        ending at ``k`` predicts ``k + lat/step`` and the first 39 samples get NaN (no prediction, not scored).
        On any other trace it is the online procedure described in the module docstring (the same numbers as
        feeding the samples one by one to :meth:`update` and :meth:`predict`).
        """
        z = to_components(trace.position_m, trace.orientation_xyzw)
        lags = self.model.lags
        outs = [np.full_like(z, np.nan) for _ in lats_s]
        try:
            check_even(trace, self.model.step_s)
            even = True
        except ValueError:
            even = False
        if even:
            if len(z) >= lags:
                windows = sliding_window_view(z, lags, axis=0)  # (M, 7, lags)
                for out, pred in zip(outs, _predict_windows(self.model, windows, lats_s), strict=True):
                    out[lags - 1 :] = pred
            return [from_components(out) for out in outs]
        t = trace.t_s
        grid = t[:, None] - self.model.step_s * np.arange(lags - 1, -1, -1)[None, :]
        grid[:, -1] = t
        ready = grid[:, 0] >= t[0] - 1e-9
        for out in outs:
            out[~ready] = z[~ready]
        if np.any(ready):
            g = np.maximum(grid[ready], t[0])
            windows = _interp_components(t, z, g.reshape(-1)).reshape(g.shape[0], g.shape[1], 7)
            preds = _predict_windows(self.model, np.ascontiguousarray(windows.transpose(0, 2, 1)), lats_s)
            for out, pred in zip(outs, preds, strict=True):
                out[ready] = pred
        return [from_components(out) for out in outs]


def _interp_components(times: np.ndarray, z: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Components (len(grid), 7) at ``grid`` times: positions linearly, the quaternion by SLERP
    (:func:`predictor.quaternion.slerp`, scipy's computation), written back in the ``qw, qx, qy, qz`` order. A
    time between two samples uses only those two."""
    out = np.empty((len(grid), 7))
    for i in range(3):
        out[:, i] = np.interp(grid, times, z[:, i])
    q_xyzw = np.hstack([z[:, 4:7], z[:, 3:4]])
    q = slerp(times, q_xyzw, grid)
    out[:, 3] = q[:, 3]
    out[:, 4:7] = q[:, 0:3]
    return out
