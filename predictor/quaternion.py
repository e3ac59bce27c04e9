"""Quaternion and pose helpers on numpy arrays: the vectorised half of the project's quaternion toolkit.

Every function here takes and returns quaternions in scalar-last order ``(x, y, z, w)`` (the project's boundary
convention, see docs/conventions.md). Arrays may have any leading shape; the last axis holds the four components
(three for vectors and rotation vectors). Angles are radians unless a name ends in ``_deg``; rotation vectors are
radians (axis times angle); angular velocities rad/s.

:mod:`predictor.quaternion_floats` has the same operations on plain-float tuples, for the live filters that call
them once per sample (numpy's per-call overhead is too much there); tests/predictor/test_quaternion_toolkit.py
checks the two against each other and against ``scipy.spatial.transform.Rotation``.
"""

from __future__ import annotations

import numpy as np

#: below this rotation angle (rad) :func:`exp_rotvec` uses its Taylor series by default (the ``kalman`` filter's)
EXP_SMALL_ANGLE_RAD = 1e-6
#: below this norm of the vector part :func:`log_shortest` takes the limit 2 of ``2 atan2(s, w) / s``
LOG_SMALL_NORM = 1e-12


def normalise(q_xyzw: np.ndarray) -> np.ndarray:
    """Unit quaternions (scalar last). A zero quaternion becomes the identity rather than NaN."""
    q = np.asarray(q_xyzw, dtype=float)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    out = np.divide(q, norm, out=np.zeros_like(q), where=norm > 0)
    zero = norm[..., 0] == 0
    if np.any(zero):
        out[zero] = (0.0, 0.0, 0.0, 1.0)
    return out


def conjugate(q_xyzw: np.ndarray) -> np.ndarray:
    """The conjugate ``(-x, -y, -z, w)`` (scalar last); the inverse of a unit quaternion."""
    q = np.array(q_xyzw, dtype=float)
    q[..., :3] *= -1.0
    return q


def multiply(a_xyzw: np.ndarray, b_xyzw: np.ndarray) -> np.ndarray:
    """The Hamilton product ``a * b`` (scalar last; the rotation ``b`` first, then ``a``), broadcasting over
    leading axes."""
    a = np.asarray(a_xyzw, dtype=float)
    b = np.asarray(b_xyzw, dtype=float)
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def rotate(q_xyzw: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The vectors ``v`` rotated by the unit quaternions ``q`` (scalar last), ``q v q^-1``, broadcasting over
    leading axes (for example (N, 4) quaternions and one (3,) vector give (N, 3))."""
    q = np.asarray(q_xyzw, dtype=float)
    u, w = q[..., :3], q[..., 3:]
    c = 2.0 * np.cross(u, v)
    return v + w * c + np.cross(u, c)


def mirror_z(q_xyzw: np.ndarray) -> np.ndarray:
    """The rotation seen in a frame with z mirrored, ``(x, y, z, w) -> (-x, -y, z, w)`` (scalar last): WebXR <->
    Unity (docs/conventions.md, ``R_u = S R S`` with ``S = diag(1, 1, -1)``). Its own inverse."""
    return np.asarray(q_xyzw, dtype=float) * np.array([-1.0, -1.0, 1.0, 1.0])


def to_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices of unit quaternions (scalar last): ``to_matrix(q) @ v == rotate(q, v)``.
    Filled in place, element by element (the renderer calls it for one quaternion several times a frame, where
    stacking nested lists of arrays cost more than the arithmetic)."""
    q = np.asarray(q_xyzw, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.empty((*q.shape[:-1], 3, 3))
    m[..., 0, 0], m[..., 0, 1], m[..., 0, 2] = 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)
    m[..., 1, 0], m[..., 1, 1], m[..., 1, 2] = 2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)
    m[..., 2, 0], m[..., 2, 1], m[..., 2, 2] = 2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)
    return m


def exp_rotvec(rotvec: np.ndarray, small_angle_rad: float = EXP_SMALL_ANGLE_RAD) -> np.ndarray:
    """Unit quaternions (scalar last) of rotation vectors (rad): ``(sin(a/2) r / a, cos(a/2))`` with ``a = |r|``.

    Below ``small_angle_rad`` the factor ``sin(a/2) / a`` is its Taylor series ``1/2 - a^2/48``. The default is the
    ``kalman`` filter's branch; ``cv`` passes :data:`LOG_SMALL_NORM` (its own, which keeps its numbers).
    """
    rv = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(rv, axis=-1, keepdims=True)
    small = angle < small_angle_rad
    k = np.where(small, 0.5 - angle * angle / 48.0, np.sin(0.5 * angle) / np.where(small, 1.0, angle))
    return np.concatenate([k * rv, np.cos(0.5 * angle)], axis=-1)


def _shortest_log(d: np.ndarray, dt_s) -> np.ndarray:
    d = np.where(d[..., 3:4] < 0, -d, d)
    s = np.linalg.norm(d[..., :3], axis=-1, keepdims=True)
    big = s > LOG_SMALL_NORM
    k = np.where(big, 2.0 * np.arctan2(s, d[..., 3:4]) / np.where(big, s, 1.0), 2.0)
    if dt_s is not None:
        k = k / np.asarray(dt_s, dtype=float)[..., None]
    return d[..., :3] * k


def log_shortest(q_xyzw: np.ndarray) -> np.ndarray:
    """Rotation vectors (rad, angle <= pi) of unit quaternions (scalar last), the short way round: ``q`` and
    ``-q`` give the same vector. The inverse of :func:`exp_rotvec`."""
    return _shortest_log(np.asarray(q_xyzw, dtype=float), None)


def angular_velocity(q_from_xyzw: np.ndarray, q_to_xyzw: np.ndarray, dt_s) -> np.ndarray:
    """World-frame angular velocities (rad/s) that turn ``q_from`` into ``q_to`` in ``dt_s`` seconds (unit
    quaternions, scalar last; ``dt_s`` a number or an array of the leading shape): ``log(q_to q_from^-1) / dt_s``,
    the shortest rotation (``cv``'s estimate; either quaternion's sign does not matter)."""
    return _shortest_log(multiply(q_to_xyzw, conjugate(q_from_xyzw)), dt_s)


def rotation_angle_rad(q_xyzw: np.ndarray) -> np.ndarray:
    """The angle of each rotation, ``2 atan2(|(x, y, z)|, |w|)`` in [0, pi] (scalar last; any norm, either sign).
    Accurate for small angles too (unlike an arccos)."""
    q = np.asarray(q_xyzw, dtype=float)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., :3], axis=-1), np.abs(q[..., 3]))


def geodesic_angle_rad(q1_xyzw: np.ndarray, q2_xyzw: np.ndarray, *, assume_unit: bool = False) -> np.ndarray:
    """The rotation angle between two orientations (scalar last), ``2 acos(min(1, |<q1, q2>|))`` after
    normalising both (``assume_unit``: the inputs are unit quaternions, not normalised again).

    ``q`` and ``-q`` are the same rotation (angle 0). Range [0, pi]. The arccos loses precision for angles below
    about 1e-7 rad; :func:`rotation_angle_rad` of ``q1^-1 q2`` does not.
    """
    a = np.asarray(q1_xyzw, dtype=float)
    b = np.asarray(q2_xyzw, dtype=float)
    if assume_unit:
        return 2 * np.arccos(np.minimum(1.0, np.abs(np.sum(a * b, axis=-1))))
    norms = np.sqrt(np.einsum("...i,...i->...", a, a) * np.einsum("...i,...i->...", b, b))
    dot = np.abs(np.einsum("...i,...i->...", a, b))
    with np.errstate(divide="ignore", invalid="ignore"):
        cos_half = np.where(norms > 0, dot / norms, 1.0)
    return 2.0 * np.arccos(np.minimum(1.0, cos_half))


def geodesic_angle_deg(q1_xyzw: np.ndarray, q2_xyzw: np.ndarray, *, assume_unit: bool = False) -> np.ndarray:
    """:func:`geodesic_angle_rad` in degrees (scalar-last quaternions)."""
    return np.degrees(geodesic_angle_rad(q1_xyzw, q2_xyzw, assume_unit=assume_unit))


def paper_angle_rad(q_measured_xyzw: np.ndarray, q_predicted_xyzw: np.ndarray) -> np.ndarray:
    """What the paper's published code scored: the norm of the quaternion logarithm of ``q^-1 * q_hat``.

    This is pyquaternion's ``Quaternion.distance(q, q_hat)`` on the raw (not normalised) 4-vectors, scalar last:
    ``sqrt(ln(|r|)^2 + acos(r_w / |r|)^2)`` with ``r = q^-1 * q_hat``. For unit quaternions close together it is
    half the rotation angle; it does not treat ``q`` and ``-q`` as one rotation (a sign flip scores about pi), and
    unnormalised predictions can score more than pi. Kept only to reproduce the paper's numbers.
    """
    q = np.asarray(q_measured_xyzw, dtype=float)
    q_hat = np.asarray(q_predicted_xyzw, dtype=float)
    inverse = conjugate(q) / np.sum(q * q, axis=-1, keepdims=True)
    r = multiply(inverse, q_hat)
    r_norm = np.linalg.norm(r, axis=-1)
    v_norm = np.linalg.norm(r[..., :3], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cos_half = np.clip(r[..., 3] / r_norm, -1.0, 1.0)
        angle = np.where(v_norm < 1e-17, 0.0, np.arccos(cos_half))  # pyquaternion's "real quaternion" branch
        return np.sqrt(np.log(r_norm) ** 2 + angle**2)


def sign_continuous(q_xyzw: np.ndarray) -> np.ndarray:
    """A copy of a (N, 4) scalar-last quaternion sequence with signs flipped so that consecutive quaternions have
    ``<q_k-1, q_k> >= 0`` (the same rotations, without the jumps between ``q`` and ``-q``)."""
    q = np.array(q_xyzw, dtype=float)
    if len(q) < 2:
        return q
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.concatenate([[False], dots < 0])
    sign = np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)
    return q * sign[:, None]


def _rotvec_of(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (radians) of unit quaternions (scalar last), the short way round, as scipy's
    ``as_rotvec`` computes them (its small-angle branch below 1e-3 rad): :func:`slerp`'s, which matches scipy."""
    q = np.where(q[..., 3:4] < 0, -q, q)
    v_norm = np.linalg.norm(q[..., :3], axis=-1)
    angle = 2.0 * np.arctan2(v_norm, q[..., 3])
    small = angle <= 1e-3
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(small, 2.0 + angle**2 / 12 + 7 * angle**4 / 2880, angle / np.sin(angle / 2))
    return q[..., :3] * scale[..., None]


def _quat_of(rotvec: np.ndarray) -> np.ndarray:
    """Unit quaternions (scalar last) of rotation vectors (radians), as scipy's ``from_rotvec`` computes them."""
    angle = np.linalg.norm(rotvec, axis=-1)
    small = angle <= 1e-3
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(small, 0.5 - angle**2 / 48 + angle**4 / 3840, np.sin(angle / 2) / angle)
    return np.concatenate([rotvec * scale[..., None], np.cos(angle / 2)[..., None]], axis=-1)


def slerp(t_knots: np.ndarray, q_knots_xyzw: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of (K, 4) scalar-last quaternions at times ``t`` (within the knots).

    The same computation as ``scipy.spatial.transform.Slerp(t_knots, Rotation.from_quat(q))(t).as_quat()``
    (the short way between neighbours, the result's sign following the earlier knot, a time equal to a knot
    taken from the segment before it) without building Rotation objects, which costs most of the time for
    many small interpolations. scipy is the test oracle (tests/predictor/test_quaternion_metrics.py).
    """
    tk = np.asarray(t_knots, dtype=float)
    q = normalise(q_knots_xyzw)
    t = np.asarray(t, dtype=float)
    if len(tk) < 2:
        raise ValueError("slerp needs at least 2 knots")
    if t.size and (t.min() < tk[0] or t.max() > tk[-1]):
        raise ValueError(f"interpolation times must be within [{tk[0]}, {tk[-1]}]")
    ind = np.searchsorted(tk, t) - 1
    ind[t == tk[0]] = 0
    alpha = (t - tk[ind]) / (tk[ind + 1] - tk[ind])
    q0 = q[ind]
    rel = multiply(conjugate(q0), q[ind + 1])
    return multiply(q0, _quat_of(_rotvec_of(rel) * alpha[..., None]))
