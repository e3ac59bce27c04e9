"""Head speeds from a pose trace: linear (m/s) and angular (deg/s), Savitzky-Golay smoothed.

The paper (Gül et al., ACM MM 2020, figures 6 and 7) smooths with a Savitzky-Golay filter of window 29
samples and polynomial order 4 (145 ms at its 5 ms step). Linear velocity is the smoothed sequence of
position differences divided by each step's duration. Angular velocity is taken from the *relative rotation*
between successive orientations (``R_k^-1 R_k+1`` as a rotation vector over the step's duration, in the
head's own frame), so it is the true rotation rate: a sign flip of the quaternion (q and -q are the same
rotation) changes nothing, and there are no Euler-angle wrap-arounds or gimbal effects (the paper
differentiated Euler angles instead). The three components of each velocity are smoothed, then the norm is taken.

Quaternions are scalar last ``(x, y, z, w)``. Times in seconds. Velocities have one value per step:
``N - 1`` for ``N`` samples; the time of each is the step's midpoint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter
from scipy.spatial.transform import Rotation

#: the paper's Savitzky-Golay window (samples) and polynomial order
SG_WINDOW = 29
SG_POLYORDER = 4


@dataclass(frozen=True)
class Speeds:
    """Speeds of one trace, one value per step between successive samples.

    Attributes:
        t_s: (N-1,) midpoint time of each step, seconds.
        linear_m_s: (N-1,) linear speed, metres per second.
        angular_deg_s: (N-1,) angular speed (rotation rate), degrees per second.
    """

    t_s: np.ndarray
    linear_m_s: np.ndarray
    angular_deg_s: np.ndarray


def _step_durations_s(t_s: np.ndarray) -> np.ndarray:
    t_s = np.asarray(t_s, dtype=float).reshape(-1)
    if t_s.size < 2:
        raise ValueError(f"speeds need at least 2 samples, got {t_s.size}")
    dt_s = np.diff(t_s)
    if not np.all(dt_s > 0):
        k = int(np.argmax(~(dt_s > 0)))
        raise ValueError(f"time must increase strictly: sample {k + 1} at {t_s[k + 1]} s follows {t_s[k]} s")
    return dt_s


def _smooth(values: np.ndarray, window: int, polyorder: int) -> np.ndarray:
    """Savitzky-Golay smoothing along axis 0; the window shrinks (odd, > polyorder) for short series."""
    n = values.shape[0]
    window = min(window, n if n % 2 == 1 else n - 1)
    if window <= polyorder:
        return values  # too few steps to fit the polynomial: leave the differences as they are
    return savgol_filter(values, window_length=window, polyorder=polyorder, axis=0)


def linear_velocity_m_s(
    t_s: np.ndarray, position_m: np.ndarray, window: int = SG_WINDOW, polyorder: int = SG_POLYORDER
) -> np.ndarray:
    """(N-1, 3) smoothed linear velocity in m/s from (N,) times in s and (N, 3) positions in m."""
    dt_s = _step_durations_s(t_s)
    position_m = np.asarray(position_m, dtype=float)
    if position_m.shape != (dt_s.size + 1, 3):
        raise ValueError(f"position_m must have shape ({dt_s.size + 1}, 3), got {position_m.shape}")
    return _smooth(np.diff(position_m, axis=0) / dt_s[:, None], window, polyorder)


def angular_velocity_rad_s(
    t_s: np.ndarray, orientation_xyzw: np.ndarray, window: int = SG_WINDOW, polyorder: int = SG_POLYORDER
) -> np.ndarray:
    """(N-1, 3) smoothed angular velocity in rad/s, head frame, from (N, 4) quaternions (x, y, z, w).

    Each step's rotation is ``R_k^-1 R_k+1`` as a rotation vector (angle in [0, pi], so q and -q give the same
    step), divided by the step's duration.
    """
    dt_s = _step_durations_s(t_s)
    q = np.asarray(orientation_xyzw, dtype=float)
    if q.shape != (dt_s.size + 1, 4):
        raise ValueError(f"orientation_xyzw must have shape ({dt_s.size + 1}, 4), got {q.shape}")
    rot = Rotation.from_quat(q)  # normalises each quaternion
    step_rotvec_rad = (rot[:-1].inv() * rot[1:]).as_rotvec()
    return _smooth(step_rotvec_rad / dt_s[:, None], window, polyorder)


def speeds(
    t_s: np.ndarray,
    position_m: np.ndarray,
    orientation_xyzw: np.ndarray,
    window: int = SG_WINDOW,
    polyorder: int = SG_POLYORDER,
) -> Speeds:
    """Linear speed (m/s) and angular speed (deg/s) of a trace, one value per step."""
    t_s = np.asarray(t_s, dtype=float).reshape(-1)
    linear = np.linalg.norm(linear_velocity_m_s(t_s, position_m, window, polyorder), axis=1)
    omega_rad_s = angular_velocity_rad_s(t_s, orientation_xyzw, window, polyorder)
    angular = np.degrees(np.linalg.norm(omega_rad_s, axis=1))
    return Speeds(t_s=0.5 * (t_s[:-1] + t_s[1:]), linear_m_s=linear, angular_deg_s=angular)


def euler_angles_deg(orientation_xyzw: np.ndarray) -> np.ndarray:
    """(N, 3) yaw, pitch, roll in degrees, unwrapped over time (continuous, may leave [-180, 180]).

    The paper's decomposition: scipy ``as_euler('ZXY')`` (intrinsic z, then x, then y) read as roll (about
    the viewing axis z), pitch (about x) and yaw (about the up axis y) in the HoloLens/Unity frame (+y up, +z forward).
    """
    roll_pitch_yaw_rad = Rotation.from_quat(np.asarray(orientation_xyzw, dtype=float)).as_euler("ZXY")
    yaw_pitch_roll_rad = roll_pitch_yaw_rad[:, ::-1]
    return np.degrees(np.unwrap(yaw_pitch_roll_rad, axis=0))
