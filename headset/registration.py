"""Registration error: how far the pose a frame was rendered for is from where the head was when it was shown.

Both poses are head poses in the HoloLens/Unity frame (docs/conventions.md); quaternions are scalar last
``(x, y, z, w)``. The angle is the geodesic angle of the relative rotation (the smallest rotation taking one
orientation to the other, so ``q`` and ``-q`` give 0 deg); the distance is the Euclidean distance between the
two positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from predictor import quaternion


@dataclass(frozen=True)
class RegistrationError:
    """The error of one shown frame.

    Attributes:
        angle_deg: geodesic angle between rendered-for and true orientation, degrees, in [0, 180].
        position_m: distance between rendered-for and true position, metres.
    """

    angle_deg: float
    position_m: float


def geodesic_angle_deg(q_a_xyzw: np.ndarray, q_b_xyzw: np.ndarray) -> np.ndarray:
    """Geodesic angle in degrees between orientations ``q_a`` and ``q_b`` (each (4,) or (N, 4), scalar last).

    Quaternions need not be unit length (both are normalised); a zero quaternion raises ``ValueError``.
    """
    a, b = np.asarray(q_a_xyzw, dtype=float), np.asarray(q_b_xyzw, dtype=float)
    if np.any(np.linalg.norm(a, axis=-1) == 0) or np.any(np.linalg.norm(b, axis=-1) == 0):
        raise ValueError("a zero quaternion is not a rotation")
    return quaternion.geodesic_angle_deg(a, b)


def position_distance_m(p_a_m: np.ndarray, p_b_m: np.ndarray) -> np.ndarray:
    """Euclidean distance in metres between positions ``p_a`` and ``p_b`` (each (3,) or (N, 3))."""
    return np.linalg.norm(np.asarray(p_a_m, dtype=float) - np.asarray(p_b_m, dtype=float), axis=-1)


def registration_error(
    rendered_position_m: np.ndarray,
    rendered_orientation_xyzw: np.ndarray,
    true_position_m: np.ndarray,
    true_orientation_xyzw: np.ndarray,
) -> RegistrationError:
    """The registration error of one frame: rendered-for pose against the true pose when it was shown."""
    angle = float(geodesic_angle_deg(rendered_orientation_xyzw, true_orientation_xyzw))
    distance = float(position_distance_m(rendered_position_m, true_position_m))
    return RegistrationError(angle_deg=angle, position_m=distance)


@dataclass(frozen=True)
class ErrorSummary:
    """Mean and 95th percentile of a set of per-frame errors (``nan`` when there are none)."""

    mean: float
    p95: float
    n: int

    @classmethod
    def of(cls, values: list[float] | np.ndarray) -> ErrorSummary:
        arr = np.asarray(values, dtype=float)
        if arr.size == 0:
            return cls(mean=float("nan"), p95=float("nan"), n=0)
        return cls(mean=float(np.mean(arr)), p95=float(np.percentile(arr, 95)), n=int(arr.size))

    def as_dict(self) -> dict[str, float | int | None]:
        """JSON-ready: ``nan`` becomes ``None`` (JSON has no NaN)."""
        return {
            "mean": None if np.isnan(self.mean) else self.mean,
            "p95": None if np.isnan(self.p95) else self.p95,
            "n": self.n,
        }
