"""The one online interface that every pose predictor implements."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from predictor.pose import Pose


class Predictor(ABC):
    """An online head-pose predictor.

    Feed it measurements in time order with :meth:`update`; ask it for the pose at any time at or after the last
    measurement with :meth:`predict`. Orientation quaternions are scalar last ``(x, y, z, w)`` on the way in and on
    the way out; returned quaternions are unit length. Positions are metres, times seconds.
    """

    #: the registry name (``baseline``, ``kalman-paper``, ...)
    name: str = ""

    @abstractmethod
    def update(self, t_s: float, position_m: np.ndarray, orientation_xyzw: np.ndarray) -> None:
        """Take one measurement taken at ``t_s`` seconds."""

    @abstractmethod
    def predict(self, t_s: float) -> Pose:
        """The predicted pose at ``t_s`` seconds (normally the last measurement's time plus a look-ahead)."""

    @abstractmethod
    def reset(self) -> None:
        """Forget every measurement (a new session, or after a long gap)."""
