"""Prediction error metrics.

Position error: Euclidean distance in metres. Angular error, in degrees, by one of two metrics:
- ``geodesic`` (default): the true rotation angle between measured and predicted orientation,
  ``2 acos(min(1, |<q, q_hat>|))`` after normalising both.
- ``paper``: what the paper's published code scored (pyquaternion's ``Quaternion.distance``: the norm of the
  quaternion logarithm of ``q^-1 q_hat`` on the raw 4-vectors; half the angle for small errors, about 180 degrees
  for a sign flip). See :func:`predictor.quaternion.paper_angle_rad`.

Quaternions are scalar last ``(x, y, z, w)``.
"""

from __future__ import annotations

import numpy as np

from predictor.quaternion import geodesic_angle_rad, paper_angle_rad

METRICS = ("geodesic", "paper")

#: the per-run summary columns, in results.csv order (after method, trace, lat_ms)
SUMMARY_COLUMNS = (
    "mae_pos_m",
    "mae_ang_deg",
    "rmse_pos_m",
    "rmse_ang_deg",
    "p99_ang_deg",
    "max_ang_deg",
    "n_gt10",
    "n_gt45",
)

#: results.csv's columns, exactly (docs/evaluation.md): which run, then its summary
RESULT_COLUMNS = ("method", "trace", "lat_ms", *SUMMARY_COLUMNS)


def position_error_m(true_m: np.ndarray, pred_m: np.ndarray) -> np.ndarray:
    """Euclidean distance per row, metres."""
    return np.linalg.norm(np.asarray(true_m) - np.asarray(pred_m), axis=-1)


def angle_error_deg(true_xyzw: np.ndarray, pred_xyzw: np.ndarray, metric: str = "geodesic") -> np.ndarray:
    """Angular error per row in degrees, by ``metric`` (``geodesic`` or ``paper``)."""
    if metric == "geodesic":
        return np.rad2deg(geodesic_angle_rad(true_xyzw, pred_xyzw))
    if metric == "paper":
        return np.rad2deg(paper_angle_rad(true_xyzw, pred_xyzw))
    raise ValueError(f"unknown angle metric {metric!r}; choose from {', '.join(METRICS)}")


def summarise(pos_err_m: np.ndarray, ang_err_deg: np.ndarray) -> dict[str, float | int]:
    """MAE, RMSE, 99th percentile (numpy's default linear interpolation), maximum, and the number of predictions
    off by more than 10 and 45 degrees. NaN everywhere (counts 0) when nothing was scored."""
    pos = np.asarray(pos_err_m, dtype=float)
    ang = np.asarray(ang_err_deg, dtype=float)
    if pos.size == 0:
        nan = float("nan")
        return dict(zip(SUMMARY_COLUMNS, [nan] * 6 + [0, 0], strict=True))
    return {
        "mae_pos_m": float(np.mean(pos)),
        "mae_ang_deg": float(np.mean(ang)),
        "rmse_pos_m": float(np.sqrt(np.mean(pos**2))),
        "rmse_ang_deg": float(np.sqrt(np.mean(ang**2))),
        "p99_ang_deg": float(np.percentile(ang, 99)),
        "max_ang_deg": float(np.max(ang)),
        "n_gt10": int(np.count_nonzero(ang > 10.0)),
        "n_gt45": int(np.count_nonzero(ang > 45.0)),
    }
