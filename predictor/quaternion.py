"""Quaternion helpers on numpy arrays.

Every function here takes and returns quaternions in scalar-last order ``(x, y, z, w)`` (the project's
boundary
convention, see docs/conventions.md) unless its name says ``wxyz``. Arrays may have any leading shape; the
last axis
holds the four components. Angles are radians unless a name ends in ``_deg``.
"""

from __future__ import annotations

import numpy as np


def normalise(q_xyzw: np.ndarray) -> np.ndarray:
    """Unit quaternions (scalar last). A zero quaternion becomes the identity rather than NaN."""
    q = np.asarray(q_xyzw, dtype=float)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    out = np.divide(q, norm, out=np.zeros_like(q), where=norm > 0)
    zero = norm[..., 0] == 0
    if np.any(zero):
        out[zero] = (0.0, 0.0, 0.0, 1.0)
    return out


def xyzw_to_wxyz(q_xyzw: np.ndarray) -> np.ndarray:
    """Reorder scalar-last quaternions to scalar-first ``(w, x, y, z)``."""
    q = np.asarray(q_xyzw, dtype=float)
    return q[..., [3, 0, 1, 2]]


def wxyz_to_xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    """Reorder scalar-first ``(w, x, y, z)`` quaternions to scalar-last ``(x, y, z, w)``."""
    q = np.asarray(q_wxyz, dtype=float)
    return q[..., [1, 2, 3, 0]]


def conjugate(q_xyzw: np.ndarray) -> np.ndarray:
    """The conjugate ``(-x, -y, -z, w)``."""
    q = np.array(q_xyzw, dtype=float)
    q[..., :3] *= -1.0
    return q


def multiply(a_xyzw: np.ndarray, b_xyzw: np.ndarray) -> np.ndarray:
    """The Hamilton product ``a * b`` (scalar last), broadcasting over leading axes."""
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


def geodesic_angle_rad(q1_xyzw: np.ndarray, q2_xyzw: np.ndarray) -> np.ndarray:
    """The rotation angle between two orientations, ``2 acos(min(1, |<q1, q2>|))`` after normalising both.

    ``q`` and ``-q`` are the same rotation (angle 0). Range [0, pi].
    """
    a = np.asarray(q1_xyzw, dtype=float)
    b = np.asarray(q2_xyzw, dtype=float)
    norms = np.sqrt(np.einsum("...i,...i->...", a, a) * np.einsum("...i,...i->...", b, b))
    dot = np.abs(np.einsum("...i,...i->...", a, b))
    with np.errstate(divide="ignore", invalid="ignore"):
        cos_half = np.where(norms > 0, dot / norms, 1.0)
    return 2.0 * np.arccos(np.minimum(1.0, cos_half))


def paper_angle_rad(q_measured_xyzw: np.ndarray, q_predicted_xyzw: np.ndarray) -> np.ndarray:
    """What the paper's published code scored: the norm of the quaternion logarithm of ``q^-1 * q_hat``.

    This is pyquaternion's ``Quaternion.distance(q, q_hat)`` on the raw (not normalised) 4-vectors:
    ``sqrt(ln(|r|)^2 + acos(r_w / |r|)^2)`` with ``r = q^-1 * q_hat``. For unit quaternions close together it
    is
    half the rotation angle; it does not treat ``q`` and ``-q`` as one rotation (a sign flip scores about
    pi), and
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
    """A copy of a (N, 4) quaternion sequence with signs flipped so that consecutive quaternions have
    ``<q_k-1,
    q_k> >= 0`` (the same rotations, without the jumps between ``q`` and ``-q``)."""
    q = np.array(q_xyzw, dtype=float)
    if len(q) < 2:
        return q
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.concatenate([[False], dots < 0])
    sign = np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)
    return q * sign[:, None]


def _rotvec_of(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (radians) of unit quaternions, taking the short way round (as scipy's ``as_rotvec``)."""
    q = np.where(q[..., 3:4] < 0, -q, q)
    v_norm = np.linalg.norm(q[..., :3], axis=-1)
    angle = 2.0 * np.arctan2(v_norm, q[..., 3])
    small = angle <= 1e-3
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(small, 2.0 + angle**2 / 12 + 7 * angle**4 / 2880, angle / np.sin(angle / 2))
    return q[..., :3] * scale[..., None]


def _quat_of(rotvec: np.ndarray) -> np.ndarray:
    """Unit quaternions (scalar last) of rotation vectors (radians), as scipy's ``from_rotvec``."""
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
