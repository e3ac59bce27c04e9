"""The no-prediction baseline: the predicted pose is the last measured one."""

from __future__ import annotations

import numpy as np

from predictor.base import Predictor
from predictor.pose import Pose
from predictor.quaternion import normalise
from predictor.traces.types import Trace


class BaselinePredictor(Predictor):
    """Predicts that the head stays where it was last measured (what a renderer without prediction shows)."""

    name = "baseline"

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    def update(self, t_s: float, position_m: np.ndarray, orientation_xyzw: np.ndarray) -> None:
        self._last = (np.array(position_m, dtype=float).reshape(3), np.array(orientation_xyzw, dtype=float))

    def predict(self, t_s: float) -> Pose:
        if self._last is None:
            raise RuntimeError("baseline: predict() before any update()")
        return Pose(float(t_s), self._last[0], normalise(self._last[1].reshape(4)))

    def predict_trace(self, trace: Trace, lat_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The prediction made at each sample for ``t_k + lat_s``: the sample itself (raw quaternions, xyzw)."""
        return trace.position_m.copy(), trace.orientation_xyzw.copy()
