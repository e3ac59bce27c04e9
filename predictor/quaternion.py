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
