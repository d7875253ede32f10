"""Rotations in one family: quaternions (w, x, y, z), rotation vectors, rotation matrices.

Plain numpy and Python floats on 3- and 4-vectors: cheap enough for a 4 ms EGM cycle
and for the agents' per-step kinematics. Quaternions are scalar first, as MuJoCo and
ABB use them; ``quat_mul(a, b)`` applies b, then a. A rotation vector is axis times
angle (rad). Matrices map a vector's coordinates in the rotated frame to the
reference frame (``world_from_body``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


# ------------------------------------------------------------------ vectors and matrices
def skew(a: ArrayLike) -> Array:
    """The cross-product matrix ``[a]x`` with ``[a]x b = a x b``."""
    x, y, z = float(a[0]), float(a[1]), float(a[2])
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def cross(a: Array, b: Array) -> Array:
    """``a x b`` for 3-vectors (numpy's ``cross`` costs ten times more on such small arrays)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def rotation_y(angle: float) -> Array:
    """Rotation by ``angle`` about +y."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _so3(r: ArrayLike, a: float, b: float) -> Array:
    """``I + a [r]x + b [r]x^2`` from floats, with ``[r]x^2 = r r^T - |r|^2 I`` (one numpy call)."""
    x, y, z = float(r[0]), float(r[1]), float(r[2])
    n = x * x + y * y + z * z
    return np.array([
        [1.0 + b * (x * x - n), -a * z + b * x * y, a * y + b * x * z],
        [a * z + b * x * y, 1.0 + b * (y * y - n), -a * x + b * y * z],
        [-a * y + b * x * z, a * x + b * y * z, 1.0 + b * (z * z - n)],
    ])


def _angle(r: ArrayLike) -> float:
    return math.sqrt(float(r[0]) ** 2 + float(r[1]) ** 2 + float(r[2]) ** 2)


def rotvec_to_matrix(r: ArrayLike) -> Array:
    """Rodrigues' formula: the rotation matrix of rotation vector r."""
    t = _angle(r)
    if t < 1e-6:
        return _so3(r, 1.0, 0.5)
    return _so3(r, math.sin(t) / t, (1.0 - math.cos(t)) / (t * t))


def matrix_to_rotvec(R: ArrayLike) -> Array:
    """The rotation vector of a rotation matrix (angles below pi - 1e-6)."""
    R = np.asarray(R, dtype=np.float64)
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    cos = max(-1.0, min(1.0, 0.5 * (r00 + r11 + r22 - 1.0)))
    angle = math.acos(cos)
    scale = 0.5 if angle < 1e-6 else angle / (2.0 * math.sin(angle))
    return np.array([(r21 - r12) * scale, (r02 - r20) * scale, (r10 - r01) * scale])


def left_jacobian(r: ArrayLike) -> Array:
    """SO(3)'s left Jacobian: the spatial angular velocity ``w = J_l(r) dr``."""
    t = _angle(r)
    if t < 1e-4:
        return _so3(r, 0.5, 1.0 / 6.0)
    return _so3(r, (1.0 - math.cos(t)) / (t * t), (t - math.sin(t)) / (t ** 3))


def left_jacobian_inverse(r: ArrayLike) -> Array:
    """Inverse of SO(3)'s left Jacobian: ``dr = J_l(r)^-1 w`` for a spatial angular velocity w."""
    t = _angle(r)
    if t < 1e-4:
        return _so3(r, -0.5, 1.0 / 12.0)
    half = 0.5 * t
    return _so3(r, -0.5, (1.0 - half * math.cos(half) / math.sin(half)) / (t * t))


# ------------------------------------------------------------------ quaternions
def quat_normalize(q: ArrayLike) -> Array:
    """Unit quaternion; raises on a zero or non-finite input."""
    q = np.asarray(q, dtype=np.float64)
    norm = float(np.linalg.norm(q))
    if not math.isfinite(norm) or norm < 1e-12:
        raise ValueError(f"not a valid quaternion: {q.tolist()}")
    return q / norm


def quat_mul(a: ArrayLike, b: ArrayLike) -> Array:
    """Hamilton product a * b (apply b, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def quat_conj(q: ArrayLike) -> Array:
    """Conjugate (the inverse of a unit quaternion)."""
    return np.array([q[0], -q[1], -q[2], -q[3]], dtype=np.float64)


def quat_to_matrix(q: ArrayLike) -> Array:
    """Rotation matrix of a quaternion (w, x, y, z); normalises a near-unit input."""
    w, x, y, z = (float(v) for v in q)
    s = 2.0 / (w * w + x * x + y * y + z * z)
    return np.array([
        [1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)],
        [s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)],
        [s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)],
    ])


def matrix_to_quat(m: ArrayLike) -> Array:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method)."""
    m = np.asarray(m, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = quat_normalize(q)
    return -q if q[0] < 0 else q


def quat_rotate(q: ArrayLike, v: ArrayLike) -> Array:
    """Rotate the 3-vector v by the unit quaternion q."""
    return quat_to_matrix(q) @ np.asarray(v, dtype=np.float64)


def rotvec_to_quat(r: ArrayLike) -> Array:
    """Quaternion of a rotation vector."""
    r = np.asarray(r, dtype=np.float64)
    angle = float(np.linalg.norm(r))
    if angle < 1e-15:
        return np.array([1.0, 0.0, 0.0, 0.0])
    half = 0.5 * angle
    return np.concatenate([[math.cos(half)], math.sin(half) * r / angle])


def quat_to_rotvec(q: ArrayLike) -> Array:
    """Rotation vector of a unit quaternion (the short way round, angle <= pi)."""
    q = np.asarray(q, dtype=np.float64)
    if q[0] < 0:
        q = -q
    s = float(np.linalg.norm(q[1:]))
    if s < 1e-15:
        return np.zeros(3)
    angle = 2.0 * math.atan2(s, q[0])
    return q[1:] / s * angle


def quat_angle(a: ArrayLike, b: ArrayLike) -> float:
    """Angle of the rotation between two unit quaternions, rad."""
    dot = abs(float(np.dot(a, b)))
    return 2.0 * math.acos(min(1.0, dot))


def quat_slerp(a: ArrayLike, b: ArrayLike, s: float) -> Array:
    """Spherical interpolation from a (s = 0) to b (s = 1), the short way."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if np.dot(a, b) < 0:
        b = -b
    delta = quat_mul(b, quat_conj(a))
    return quat_normalize(quat_mul(rotvec_to_quat(s * quat_to_rotvec(delta)), a))


def hemisphere(q: ArrayLike, reference: ArrayLike) -> Array:
    """q or -q, whichever lies in the hemisphere of ``reference``."""
    q = np.asarray(q, dtype=np.float64)
    return -q if float(np.dot(q, reference)) < 0 else q
