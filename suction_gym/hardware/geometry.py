"""Poses for the drivers, the real env and the twin; quaternion helpers from :mod:`suction_gym.mechanics.rotations`.

Quaternions (w, x, y, z); rotation increments are rotation vectors (axis times angle,
rad). The helpers are re-exported here so that the hardware rooms import one module.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from suction_gym.mechanics.rotations import (
    hemisphere,
    matrix_to_quat,
    quat_angle,
    quat_conj,
    quat_mul,
    quat_normalize,
    quat_rotate,
    quat_slerp,
    quat_to_matrix,
    quat_to_rotvec,
    rotvec_to_quat,
)

Array = NDArray[np.float64]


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


__all__ = ["Pose", "hemisphere", "matrix_to_quat", "quat_angle", "quat_conj", "quat_mul", "quat_normalize",
           "quat_rotate", "quat_slerp", "quat_to_matrix", "quat_to_rotvec", "rotvec_to_quat"]
