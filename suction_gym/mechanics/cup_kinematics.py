"""Kinematics of the compliant suction cup: joint coordinates against displacements.

The simulated cup is a body at the lip centre with 3 slide joints (along the rigid
end's x, y, z) followed by 3 hinge joints (about x, then y, then z, through the lip
centre). Its joint vector ``q = (sx, sy, sz, ax, ay, az)`` places the lip in the frame
of the cup's rigid end (the mount, z pointing into the object):

    p_lip = (0, 0, L0) + (sx, sy, sz),    R_lip = Rx(ax) @ Ry(ay) @ Rz(az),

so ``q = 0`` is the undeformed cup, the lip ``L0`` below the rigid end.

The calibration data and the agents use the displacement ``X`` of the design
conventions instead: the pose of the cup's rigid end in the contact (lip) frame, as
translation plus rotation vector, ``X = (p, r)`` with ``R_X = R_lip^T`` and
``p = -R_lip^T p_lip``. At rest ``X = (0, 0, -L0, 0, 0, 0)``.

Wrenches ``W = (F, tau)`` are the wrench the cup exerts on the object, in the contact
frame, about the lip centre (``Fz > 0`` pushes into the object), as in the real data
set. The joint Jacobian ``J(q)`` maps joint velocities to the lip's twist in the
contact frame, so a cup in equilibrium carries generalized spring forces
``tau_q = J(q)^T W``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

#: Neutral distance from the cup's rigid end to the lip centre, m: where the real data
#: set has zero normal force (``docs/cup_law.md``).
CUP_NEUTRAL_LENGTH = 0.0089

_EULER_SEQUENCE = "XYZ"  # intrinsic x, then y, then z: the hinge order in the model


def _as_batch(values: ArrayLike, width: int, name: str) -> tuple[NDArray[np.float64], bool]:
    array = np.asarray(values, dtype=np.float64)
    single = array.ndim == 1
    array = np.atleast_2d(array)
    if array.ndim != 2 or array.shape[1] != width:
        raise ValueError(f"{name} must have shape ({width},) or (N, {width}), got {np.shape(values)}")
    return array, single


def joints_to_displacement(q: ArrayLike, neutral_length: float = CUP_NEUTRAL_LENGTH) -> NDArray[np.float64]:
    """Displacement X (rigid end in the contact frame) for cup joint positions q."""
    joints, single = _as_batch(q, 6, "q")
    rotation = Rotation.from_euler(_EULER_SEQUENCE, joints[:, 3:])
    p_lip = joints[:, :3] + np.array([0.0, 0.0, neutral_length])
    inverse = rotation.inv()
    X = np.hstack([-inverse.apply(p_lip), inverse.as_rotvec()])
    return X[0] if single else X


def displacement_to_joints(X: ArrayLike, neutral_length: float = CUP_NEUTRAL_LENGTH) -> NDArray[np.float64]:
    """Cup joint positions q for displacements X; inverse of :func:`joints_to_displacement`."""
    displacement, single = _as_batch(X, 6, "X")
    rotation_x = Rotation.from_rotvec(displacement[:, 3:])
    lip_rotation = rotation_x.inv()
    p_lip = -lip_rotation.apply(displacement[:, :3])
    q = np.hstack([p_lip - np.array([0.0, 0.0, neutral_length]), lip_rotation.as_euler(_EULER_SEQUENCE)])
    return q[0] if single else q


def joint_jacobian(q: ArrayLike) -> NDArray[np.float64]:
    """Jacobian (6 x 6 or N x 6 x 6) from joint velocities to the lip twist in the lip frame.

    Rows are (linear velocity of the lip centre, angular velocity), both expressed in
    the contact (lip) frame. The lip centre lies on every hinge axis, so hinges add no
    linear velocity there.
    """
    joints, single = _as_batch(q, 6, "q")
    n = joints.shape[0]
    ax, ay = joints[:, 3], joints[:, 4]
    lip_rotation = Rotation.from_euler(_EULER_SEQUENCE, joints[:, 3:]).as_matrix()  # (n, 3, 3)
    rot_t = np.transpose(lip_rotation, (0, 2, 1))
    # hinge axes in the rigid-end frame: x, Rx(ax) y, Rx(ax) Ry(ay) z
    axes = np.zeros((n, 3, 3))
    axes[:, :, 0] = [1.0, 0.0, 0.0]
    axes[:, :, 1] = np.stack([np.zeros(n), np.cos(ax), np.sin(ax)], axis=1)
    axes[:, :, 2] = np.stack(
        [np.sin(ay), -np.sin(ax) * np.cos(ay), np.cos(ax) * np.cos(ay)], axis=1
    )
    jac = np.zeros((n, 6, 6))
    jac[:, :3, :3] = rot_t
    jac[:, 3:, 3:] = rot_t @ axes
    return jac[0] if single else jac


def joint_forces_from_wrench(q: ArrayLike, W: ArrayLike) -> NDArray[np.float64]:
    """Generalized spring forces ``J(q)^T W`` that balance the contact wrench W."""
    jac = joint_jacobian(q)
    wrench = np.asarray(W, dtype=np.float64)
    if jac.ndim == 2:
        return jac.T @ wrench
    return np.einsum("nij,ni->nj", jac, wrench)


def wrench_from_joint_forces(q: ArrayLike, tau_q: ArrayLike) -> NDArray[np.float64]:
    """Contact wrench W that generalized spring forces tau_q transmit: solves J^T W = tau_q."""
    jac = joint_jacobian(q)
    forces = np.asarray(tau_q, dtype=np.float64)
    if jac.ndim == 2:
        return np.linalg.solve(jac.T, forces)
    return np.linalg.solve(np.transpose(jac, (0, 2, 1)), forces[..., None])[..., 0]
