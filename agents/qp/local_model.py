"""The cup model's local linearisation at one displacement, as the two QPs use it.

Eq. 2 gives the wrench's change ``ΔW = K ΔX`` in the displacement's coordinates
(translation, rotation vector). The QPs need two things from it:

* the slope of eq. 14 (``lambda_c = W + K J_X v``): the model's local ``dW/dX``, by
  default its raw fitted slope (``slope="jacobian"``), optionally the symmetric
  positive-definite stiffness of the paper (``slope="stiffness"``);
* the elastic energy's Hessian for eq. 6. The energy is conservative in the rigid
  end's twist at the lip, ``xi = G ΔX`` (the coordinates conjugate to W, see
  :mod:`agents.qp.kinematics`), where ``dW/dxi = (dW/dX) G^-1`` is symmetric up to a
  small term in the current wrench. In X's coordinates the slope is not symmetric
  (the lever of the rigid end about the lip couples bending and shear), and forcing it
  symmetric there, as the paper's formula does, leaves nearly singular
  bending-shear directions that the controller would exploit. So the Hessian is the
  symmetric part of ``dW/dxi``, made positive definite by clipping its eigenvalues in
  commensurate units (rotations scaled by ``length``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from suction_gym.mechanics.rotations import left_jacobian, left_jacobian_inverse, skew

Array = NDArray[np.float64]

#: Slopes available for eq. 14.
SLOPES = ("jacobian", "stiffness")
#: :func:`linearise`'s defaults: m per rad making rotations commensurate, the smallest eigenvalue kept (relative).
LENGTH, EIG_FLOOR = 0.01, 0.05


def twist_from_displacement(X: Array) -> Array:
    """``G = M^-1`` (6 x 6): ``xi_w = J_l(r) dr``, ``xi_v = dp + [p]x xi_w``."""
    G = np.eye(6)
    J_l = left_jacobian(X[3:6])
    G[0:3, 3:6] = skew(X[0:3]) @ J_l
    G[3:6, 3:6] = J_l
    return G


def displacement_from_twist(X: Array) -> Array:
    """``M = dX/dxi`` (6 x 6): ``dp = xi_v - [p]x xi_w``, ``dr = J_l(r)^-1 xi_w``."""
    M = np.eye(6)
    M[0:3, 3:6] = -skew(X[0:3])
    M[3:6, 3:6] = left_jacobian_inverse(X[3:6])
    return M


@dataclass(frozen=True)
class LocalCupModel:
    """The cup model linearised at displacement X (SI units)."""

    X: Array
    slope: Array  # dW/dX for eq. 14
    hessian: Array  # symmetric positive-definite energy Hessian in twist coordinates (eq. 6)
    cholesky: Array  # upper factor L, hessian = L^T L
    twist_from_displacement: Array  # G = M^-1, xi = G dX
    slope_kind: str = "stiffness"
    wrench: Array | None = None  # the model's wrench at X, when asked for


def linearise(model, X: Array, slope: str = "stiffness", length: float = LENGTH,
              eig_floor: float = EIG_FLOOR, with_wrench: bool = False) -> LocalCupModel:
    """Linearise the cup model at X (see the module docstring).

    Args:
        model: a fitted :class:`agents.qp.cup_model.LocallyLinearCupModel`.
        X: displacement (m, rad).
        slope: ``"jacobian"`` or ``"stiffness"`` for eq. 14.
        length: m per rad to make translations and rotations commensurate when clipping.
        eig_floor: smallest eigenvalue kept, relative to the largest.
        with_wrench: also evaluate the model's wrench at X.
    """
    X = np.asarray(X, dtype=np.float64)
    if slope == "jacobian":
        B = model.jacobian(X)
    elif slope == "stiffness":
        B = model.stiffness(X)
    else:
        raise ValueError(f"slope must be one of {SLOPES}, got {slope!r}")
    P = skew(X[0:3])
    J_l = left_jacobian(X[3:6])
    # dW/dxi = B M with M = [[I, -[p]x], [0, J_l^-1]]
    H = B.copy()
    H[:, 3:6] = B[:, 3:6] @ left_jacobian_inverse(X[3:6]) - B[:, 0:3] @ P
    # rotations as arc lengths y = length * phi: H_s = D H D in N/m, D = diag(1, 1, 1, 1/length, ...)
    scale = _scale(length)
    Hs = (H + H.T) * (0.5 * scale)
    values, vectors = np.linalg.eigh(Hs)
    values = np.maximum(values, eig_floor * max(values[-1], 1e-12))
    L = (vectors * np.sqrt(values)).T * _inverse_d(length)  # L^T L = D^-1 V diag V^T D^-1 = H
    G = np.eye(6)
    G[0:3, 3:6] = P @ J_l
    G[3:6, 3:6] = J_l
    W = model.wrench(X) if with_wrench else None
    return LocalCupModel(X, B, L.T @ L, L, G, slope, W)


_SCALES: dict[float, tuple[Array, Array]] = {}


def _scales(length: float) -> tuple[Array, Array]:
    if length not in _SCALES:
        d = np.array([1.0, 1.0, 1.0, 1.0 / length, 1.0 / length, 1.0 / length])
        _SCALES[length] = (np.outer(d, d), 1.0 / d)
    return _SCALES[length]


def _scale(length: float) -> Array:
    return _scales(length)[0]


def _inverse_d(length: float) -> Array:
    return _scales(length)[1]
