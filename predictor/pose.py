"""The pose value type shared by traces, predictors and the server."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Pose:
    """A 6DoF head pose at one instant.

    Attributes:
        t_s: time in seconds (the clock of whoever measured it; for live sessions the client's clock).
        position_m: (3,) position in metres, HoloLens/Unity frame (left-handed, +y up, +z forward).
        orientation_xyzw: (4,) unit quaternion, scalar last (x, y, z, w), same frame.
    """

    t_s: float
    position_m: np.ndarray
    orientation_xyzw: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_m", np.asarray(self.position_m, dtype=float).reshape(3))
        object.__setattr__(self, "orientation_xyzw", np.asarray(self.orientation_xyzw, dtype=float).reshape(4))
