"""Unity/HoloLens and WebXR poses -> OpenGL matrices (docs/conventions.md states the conventions).

Unity (the server's frame): left-handed, +x right, +y up, +z forward. WebXR and the OpenGL world:
right-handed, +y up, -z forward. Both conversions are the reflection S = diag(1, 1, -1): p -> S p, R -> S R S,
which for a scalar-last quaternion (x, y, z, w) is (-x, -y, z, w). S is its own inverse.
"""

from __future__ import annotations

import math

import numpy as np

from predictor import quaternion
from predictor.pose import Pose

#: Where the renderer puts an asset's local origin (a standing figure's soles), in the Unity world frame, m: 2 m in
#: front of the origin, soles 0.75 m up, so that a 1.7 m figure's centre (0.85 m above its soles) is at the standing
#: eye height (server.protocol.EYE_HEIGHT_M, 1.6 m) and a head at the default pose sees it centred (docs/assets.md).
CONTENT_ANCHOR_M = np.array([0.0, 0.75, 2.0])


_MIRROR = np.array([1.0, 1.0, -1.0])
_MIRROR_RS = np.outer(_MIRROR, _MIRROR)  # S R S, elementwise
S4 = np.diag([1.0, 1.0, -1.0, 1.0])


def mirror_position(position_m: np.ndarray) -> np.ndarray:
    """Unity <-> WebXR/OpenGL position, metres: (x, y, z) -> (x, y, -z)."""
    return np.asarray(position_m, dtype=float) * _MIRROR


def mirror_quaternion(orientation_xyzw: np.ndarray) -> np.ndarray:
    """Unity <-> WebXR/OpenGL orientation, quaternion scalar last: (x, y, z, w) -> (-x, -y, z, w)."""
    return quaternion.mirror_z(np.asarray(orientation_xyzw, dtype=float))


def webxr_to_unity(position_m: np.ndarray, orientation_xyzw: np.ndarray, t_s: float = 0.0) -> Pose:
    """A WebXR viewer pose (right-handed, -z forward; quaternion x, y, z, w) as a Unity-frame Pose."""
    return Pose(t_s, mirror_position(position_m), mirror_quaternion(orientation_xyzw))


def _rotation(orientation_xyzw: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix of a quaternion (x, y, z, w), normalised first (``quaternion.to_matrix``; scipy's
    ``Rotation``, which cost the render thread more, stays its oracle in tests/test_conventions.py)."""
    q = np.asarray(orientation_xyzw, dtype=float).reshape(4)
    n = math.sqrt(float(q @ q))
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"orientation quaternion (x, y, z, w) {q.tolist()} is not a rotation")
    return quaternion.to_matrix(q / n)


def camera_to_world_gl(pose: Pose, eye_offset_m: np.ndarray | None = None) -> np.ndarray:
    """(4, 4) camera-to-world matrix in the OpenGL world for an eye of the Unity-frame head ``pose``.

    The eye sits at ``position + R @ eye_offset_m`` (Unity, head-frame offset). The OpenGL camera looks
    down its
    -z, which is the head's +z (forward) after the mirror.
    """
    r_u = _rotation(pose.orientation_xyzw)
    p_u = np.asarray(pose.position_m, dtype=float)
    if eye_offset_m is not None:
        p_u = p_u + r_u @ np.asarray(eye_offset_m, dtype=float)
    m = np.eye(4)
    m[:3, :3] = r_u * _MIRROR_RS  # S R S: the mirror flips the sign of the third row and column
    m[:3, 3] = p_u * _MIRROR
    return m


def view_matrix_gl(pose: Pose, eye_offset_m: np.ndarray | None = None) -> np.ndarray:
    """(4, 4) world-to-camera (the OpenGL view matrix) for an eye of the Unity-frame head ``pose``."""
    c = camera_to_world_gl(pose, eye_offset_m)
    v = np.eye(4)
    rt = c[:3, :3].T
    v[:3, :3] = rt
    v[:3, 3] = -rt @ c[:3, 3]
    return v


def model_matrix_gl(anchor_m: np.ndarray) -> np.ndarray:
    """(4, 4) asset-local (Unity) -> OpenGL world: translate by ``anchor_m`` (Unity, m), then mirror z."""
    t = np.eye(4)
    t[:3, 3] = np.asarray(anchor_m, dtype=float)
    return S4 @ t
