"""Small rigid-body helpers for the drivers: quaternions (w, x, y, z), poses, unit edges.

Plain numpy on 3- and 4-vectors, cheap enough for the 4 ms EGM cycle. Rotation
increments are rotation vectors (axis times angle, rad).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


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
    """3 x 3 rotation matrix of a unit quaternion."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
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


@dataclass(frozen=True)
class Pose:
    """A rigid transform: position (m) and orientation (unit quaternion, w first).

    ``a_from_b`` composition: ``(a_from_b * b_from_c)`` maps c coordinates to a.
    """

    position: Array
    quat: Array

    @staticmethod
    def from_values(values: Sequence[float]) -> Pose:
        """From 7 numbers: x, y, z (m), qw, qx, qy, qz."""
        values = [float(v) for v in values]
        if len(values) != 7:
            raise ValueError(f"a pose needs 7 values (x y z qw qx qy qz), got {len(values)}")
        return Pose(np.array(values[:3]), quat_normalize(values[3:]))

    @staticmethod
    def identity() -> Pose:
        return Pose(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))

    @property
    def rotation(self) -> Array:
        return quat_to_matrix(self.quat)

    def __mul__(self, other: Pose) -> Pose:
        return Pose(self.position + quat_rotate(self.quat, other.position), quat_normalize(quat_mul(self.quat,
                                                                                                   other.quat)))

    def inverse(self) -> Pose:
        conj = quat_conj(self.quat)
        return Pose(-quat_rotate(conj, self.position), conj)

    def as_values(self) -> list[float]:
        return [*self.position.tolist(), *self.quat.tolist()]
