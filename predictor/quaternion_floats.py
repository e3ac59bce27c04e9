"""Quaternion and pose helpers on plain floats: the scalar fast path of the project's quaternion toolkit.

The same operations as :mod:`predictor.quaternion` (numpy arrays), for one quaternion at a time, for the live
filters (``cv``, ``kalman``) that run once per sample and cannot pay numpy's per-call overhead (far more than a
float operation's). Quaternions are tuples of four floats in scalar-last
order ``(x, y, z, w)`` (docs/conventions.md), vectors and rotation vectors tuples of three; any sequence of
floats is accepted as input (a list, a tuple; not a numpy array, whose elements are slow to read one by one:
``.tolist()`` it first). Angles are radians unless a name ends in ``_deg``; angular velocities rad/s.

Where both modules have a function of the same name they compute the same formula (the arrays' order of
operations may differ in the last bit); tests/predictor/test_quaternion_toolkit.py checks them against each
other and against ``scipy.spatial.transform.Rotation``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from predictor.quaternion import EXP_SMALL_ANGLE_RAD, LOG_SMALL_NORM

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]

IDENTITY: Quat = (0.0, 0.0, 0.0, 1.0)


def as_floats(v) -> list[float]:
    """A quaternion, vector or any short sequence of numbers (a numpy array included) as a list of floats, the
    fast way for each (``ndarray.tolist``; ``float`` of each element otherwise). Component order is kept."""
    return v.tolist() if isinstance(v, np.ndarray) else [float(c) for c in v]


def multiply(a: Sequence[float], b: Sequence[float]) -> Quat:
    """The Hamilton product ``a * b`` of two quaternions ``(x, y, z, w)``: the rotation ``b`` first, then ``a``."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def conjugate(q: Sequence[float]) -> Quat:
    """The conjugate ``(-x, -y, -z, w)`` of ``q = (x, y, z, w)``; the inverse of a unit quaternion."""
    x, y, z, w = q
    return (-x, -y, -z, w)


def norm(q: Sequence[float]) -> float:
    """The Euclidean norm of ``q = (x, y, z, w)``."""
    x, y, z, w = q
    return math.sqrt(x * x + y * y + z * z + w * w)


def normalise(q: Sequence[float]) -> Quat:
    """``q = (x, y, z, w)`` divided by its norm. A zero quaternion becomes the identity (as
    :func:`predictor.quaternion.normalise`); a non-finite one stays non-finite (callers that must refuse it check
    :func:`norm` first)."""
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n == 0.0:
        return IDENTITY
    return (x / n, y / n, z / n, w / n)


def normalise_or_none(q: Sequence[float]) -> Quat | None:
    """``q = (x, y, z, w)`` divided by its norm, or None when the norm is zero or not finite: the live filters'
    check and normalisation of a measurement in one call (they refuse such a quaternion)."""
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (n > 0.0 and math.isfinite(n)):
        return None
    return (x / n, y / n, z / n, w / n)


def rotate(q: Sequence[float], v: Sequence[float]) -> Vec3:
    """The vector ``v = (vx, vy, vz)`` rotated by the unit quaternion ``q = (x, y, z, w)``: ``q v q^-1``."""
    x, y, z, w = q
    vx, vy, vz = v
    cx, cy, cz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    return (vx + w * cx + y * cz - z * cy, vy + w * cy + z * cx - x * cz, vz + w * cz + x * cy - y * cx)


def mirror_z(q: Sequence[float]) -> Quat:
    """The rotation seen in a frame with z mirrored, ``(x, y, z, w) -> (-x, -y, z, w)``: WebXR <-> Unity
    (docs/conventions.md). Its own inverse."""
    x, y, z, w = q
    return (-x, -y, z, w)


def exp_rotvec(rotvec: Sequence[float], small_angle_rad: float = EXP_SMALL_ANGLE_RAD) -> Quat:
    """The unit quaternion ``(x, y, z, w)`` of the rotation vector ``(rx, ry, rz)`` (rad, axis times angle).

    Below ``small_angle_rad`` the factor ``sin(a/2) / a`` is its Taylor series ``1/2 - a^2/48`` (the default is the
    ``kalman`` filter's branch, as :func:`predictor.quaternion.exp_rotvec`).
    """
    rx, ry, rz = rotvec
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    k = 0.5 - angle * angle / 48.0 if angle < small_angle_rad else math.sin(0.5 * angle) / angle
    return (k * rx, k * ry, k * rz, math.cos(0.5 * angle))


def log_shortest(q: Sequence[float]) -> Vec3:
    """The rotation vector (rad, angle <= pi) of the unit quaternion ``q = (x, y, z, w)``, the short way round:
    ``q`` and ``-q`` give the same vector. The inverse of :func:`exp_rotvec`."""
    x, y, z, w = q
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    s = math.sqrt(x * x + y * y + z * z)
    k = 2.0 * math.atan2(s, w) / s if s > LOG_SMALL_NORM else 2.0
    return (k * x, k * y, k * z)


def angular_velocity(q_from: Sequence[float], q_to: Sequence[float], dt_s: float) -> Vec3:
    """The world-frame angular velocity (rad/s) that turns the unit quaternion ``q_from`` into ``q_to`` (both
    ``(x, y, z, w)``) in ``dt_s`` seconds: ``log(q_to q_from^-1) / dt_s``, the shortest rotation (``cv``'s
    estimate; as :func:`predictor.quaternion.angular_velocity`)."""
    x, y, z, w = multiply(q_to, conjugate(q_from))
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    s = math.sqrt(x * x + y * y + z * z)
    k = (2.0 * math.atan2(s, w) / s if s > LOG_SMALL_NORM else 2.0) / dt_s
    return (k * x, k * y, k * z)


def rotation_angle_rad(q: Sequence[float]) -> float:
    """The angle of the rotation ``q = (x, y, z, w)``, ``2 atan2(|(x, y, z)|, |w|)`` in [0, pi] (any norm, either
    sign; accurate for small angles too)."""
    x, y, z, w = q
    return 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(w))


def geodesic_angle_rad(a: Sequence[float], b: Sequence[float]) -> float:
    """The rotation angle (rad, [0, pi]) between two orientations ``(x, y, z, w)``: ``2 acos(min(1, |<a, b>|))``
    after normalising both (``q`` and ``-q`` are the same rotation: angle 0; a zero quaternion gives 0)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    norms = math.sqrt((ax * ax + ay * ay + az * az + aw * aw) * (bx * bx + by * by + bz * bz + bw * bw))
    dot = abs(ax * bx + ay * by + az * bz + aw * bw)
    return 2.0 * math.acos(min(1.0, dot / norms)) if norms > 0.0 else 0.0


def geodesic_angle_deg(a: Sequence[float], b: Sequence[float]) -> float:
    """:func:`geodesic_angle_rad` in degrees (quaternions ``(x, y, z, w)``)."""
    return math.degrees(geodesic_angle_rad(a, b))


def slerp(q0: Sequence[float], q1: Sequence[float], u: float) -> Quat:
    """Spherical linear interpolation from ``q0`` (``u = 0``) to ``q1`` (``u = 1``), unit quaternions ``(x, y, z,
    w)``, the short way round: ``q0 exp(u log(q0^-1 q1))``, the computation (and the small-angle branch below
    1e-3 rad) of :func:`predictor.quaternion.slerp` and scipy's ``Slerp``; the result's sign follows ``q0``."""
    rx, ry, rz, rw = multiply(conjugate(q0), q1)
    if rw < 0.0:
        rx, ry, rz, rw = -rx, -ry, -rz, -rw
    s = math.sqrt(rx * rx + ry * ry + rz * rz)
    angle = 2.0 * math.atan2(s, rw)
    scale = 2.0 + angle**2 / 12 + 7 * angle**4 / 2880 if angle <= 1e-3 else angle / math.sin(angle / 2)
    vx, vy, vz = rx * scale * u, ry * scale * u, rz * scale * u
    part = math.sqrt(vx * vx + vy * vy + vz * vz)  # the angle from q0 to the result
    k = 0.5 - part**2 / 48 + part**4 / 3840 if part <= 1e-3 else math.sin(part / 2) / part
    return multiply(q0, (vx * k, vy * k, vz * k, math.cos(part / 2)))
