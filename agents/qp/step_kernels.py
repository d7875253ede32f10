"""Compiled kernels of one QP-agent step: the kinematics, the local cup model and both QPs' parameters, fused.

The numpy path of one :meth:`agents.qp.agent.QPAgent.act` makes a few hundred small numpy
calls (the block's state twice, the displacement Jacobians twice, the wrench's conversion
twice, the linearisation's ``eigh``, about 25 parameter writes, two sparse products into the
QP matrices), each costing microseconds of fixed overhead on 3- to 12-element arrays. Here
each phase is one call into numba-compiled code that writes into preallocated arrays:

* :func:`block_state` and :func:`contact_wrench`: the geometry of
  :meth:`agents.qp.kinematics.BlockTiltKinematics.state` as one flat vector (layout below)
  and :func:`suction_gym.mechanics.contact.tool_wrench_to_contact` on it;
* :func:`estimator_parameters`: the local cup model (:func:`agents.qp.local_model.linearise`,
  its eigenvalue clip included), the Jacobians and every parameter of the estimation QP,
  written straight into the compiled problem's parameter vector;
* :func:`controller_parameters`: every parameter of the control QP;
* :func:`qp_matrices`: the compiled problem's sparse map from the parameter vector to the
  dense QP data (:class:`agents.qp.fast_qp.CompiledQP`), with DAQP's bounds.

The formulas are the numpy path's, term for term (the tests compare whole episodes of both
agent presets); only the order of a few floating-point sums differs (BLAS against loops).
The linearisation keeps its eigendecomposition: the symmetrised ``dW/dxi`` has a negative
eigenvalue at every step of the recorded episodes, so its clip is always active and a
Cholesky test could never skip it.

numba is optional at run time: :data:`COMPILED` says whether it imported. Without it the
functions are plain Python (correct but slow; the tests run them against the compiled ones)
and the agent takes its numpy path.

State vector layout (:data:`STATE_SIZE` floats): ``R_o`` (9, row-major), ``p_o`` (3), ``R_c`` (9),
``p_c`` (3), ``R_w`` (9), ``p_w`` (3), ``p_re`` (3), the pivot edge's ends (6), ``X`` (6).
Geometry vector (:func:`geometry_vector`): pivot (3), centre from pivot (3), contact point (3)
and rotation (9) in the block's frame, edge ends (6), tool from rigid end (3), the face's
outward normal (3), the block's weight (1).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agents.qp.jit import COMPILED as COMPILED  # re-exported: callers ask the kernels module
from agents.qp.jit import Array, IntArray
from agents.qp.jit import njit as _njit

#: Offsets in the state vector.
R_O, P_O, R_C, P_C, R_W, P_W, P_RE, EDGES, X_AT = 0, 9, 12, 21, 24, 33, 36, 39, 45
STATE_SIZE = 51
GEOMETRY_SIZE = 31
#: Parameters of the estimation QP, in the order of :func:`estimator_parameters`' offsets.
ESTIMATOR_PARAMETERS = ("p_vr", "p_edge", "p_linear", "p_LJ", "p_Lc", "p_Ld", "p_min_rate", "p_offset_low",
                        "p_offset_high")
#: Parameters of the control QP, in the order of :func:`controller_parameters`' offsets (-1: absent).
CONTROLLER_PARAMETERS = ("p_goal", "p_edge", "p_To", "p_KJ", "p_JX", "p_trust", "p_torsion", "p_W", "p_linear",
                         "p_LJ", "p_rot", "p_dlam", "p_threshold", "p_mu", "p_slack_max")


def geometry_vector(kinematics: Any) -> Array:
    """The task's constant geometry (see the module docstring) from a :class:`BlockTiltKinematics`."""
    k = kinematics
    return np.concatenate([k.pivot, k.centre_from_pivot, k.contact_point_object, np.ravel(k.contact_rotation_object),
                           np.ravel(k.edge_points_object), k.tool_from_rigid_end, k.contact_normal_object,
                           [k.weight]]).astype(np.float64)


# ------------------------------------------------------------------ rotations (as suction_gym.mechanics.rotations)
@_njit(cache=True, nogil=True)
def _so3(x: float, y: float, z: float, a: float, b: float, M: Array) -> None:
    """``I + a [r]x + b [r]x^2`` into M (3, 3)."""
    n = x * x + y * y + z * z
    M[0, 0] = 1.0 + b * (x * x - n)
    M[0, 1] = -a * z + b * x * y
    M[0, 2] = a * y + b * x * z
    M[1, 0] = a * z + b * x * y
    M[1, 1] = 1.0 + b * (y * y - n)
    M[1, 2] = -a * x + b * y * z
    M[2, 0] = -a * y + b * x * z
    M[2, 1] = a * x + b * y * z
    M[2, 2] = 1.0 + b * (z * z - n)


@_njit(cache=True, nogil=True)
def _rotvec_to_matrix(x: float, y: float, z: float, M: Array) -> None:
    t = math.sqrt(x * x + y * y + z * z)
    if t < 1e-6:
        _so3(x, y, z, 1.0, 0.5, M)
    else:
        _so3(x, y, z, math.sin(t) / t, (1.0 - math.cos(t)) / (t * t), M)


@_njit(cache=True, nogil=True)
def _left_jacobian(x: float, y: float, z: float, M: Array) -> None:
    t = math.sqrt(x * x + y * y + z * z)
    if t < 1e-4:
        _so3(x, y, z, 0.5, 1.0 / 6.0, M)
    else:
        _so3(x, y, z, (1.0 - math.cos(t)) / (t * t), (t - math.sin(t)) / (t ** 3), M)


@_njit(cache=True, nogil=True)
def _left_jacobian_inverse(x: float, y: float, z: float, M: Array) -> None:
    t = math.sqrt(x * x + y * y + z * z)
    if t < 1e-4:
        _so3(x, y, z, -0.5, 1.0 / 12.0, M)
    else:
        half = 0.5 * t
        _so3(x, y, z, -0.5, (1.0 - half * math.cos(half) / math.sin(half)) / (t * t), M)


@_njit(cache=True, nogil=True)
def _matrix_to_rotvec(R: Array, out: Array, at: int) -> None:
    """The rotation vector of R (3, 3) into out[at:at + 3]."""
    cos = max(-1.0, min(1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    angle = math.acos(cos)
    scale = 0.5 if angle < 1e-6 else angle / (2.0 * math.sin(angle))
    out[at] = (R[2, 1] - R[1, 2]) * scale
    out[at + 1] = (R[0, 2] - R[2, 0]) * scale
    out[at + 2] = (R[1, 0] - R[0, 1]) * scale


@_njit(cache=True, nogil=True)
def _skew(x: float, y: float, z: float, M: Array) -> None:
    M[0, 0], M[0, 1], M[0, 2] = 0.0, -z, y
    M[1, 0], M[1, 1], M[1, 2] = z, 0.0, -x
    M[2, 0], M[2, 1], M[2, 2] = -y, x, 0.0


@_njit(cache=True, nogil=True)
def _matmul(A: Array, B: Array, out: Array) -> None:
    """out = A @ B (out distinct from A and B)."""
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            t = 0.0
            for k in range(A.shape[1]):
                t += A[i, k] * B[k, j]
            out[i, j] = t


@_njit(cache=True, nogil=True)
def _put(vec: Array, at: int, M: Array) -> None:
    """M (rows, cols) into vec[at:] in column-major order (cvxpy's parameter layout)."""
    rows, cols = M.shape
    for j in range(cols):
        for i in range(rows):
            vec[at + i + rows * j] = M[i, j]


@_njit(cache=True, nogil=True)
def quat_to_matrix(q: Array, out: Array) -> None:
    """:func:`suction_gym.mechanics.rotations.quat_to_matrix` of q (w, x, y, z) into out (3, 3)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    s = 2.0 / (w * w + x * x + y * y + z * z)
    out[0, 0], out[0, 1], out[0, 2] = 1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)
    out[1, 0], out[1, 1], out[1, 2] = s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)
    out[2, 0], out[2, 1], out[2, 2] = s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)


# ------------------------------------------------------------------ kinematics
@_njit(cache=True, nogil=True)
def wrist_twist(position: Array, rotation: Array, new_position: Array, new_rotation: Array, out: Array) -> None:
    """:func:`agents.qp.kinematics.wrist_twist` into out (6)."""
    delta = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            t = 0.0
            for k in range(3):
                t += new_rotation[i, k] * rotation[j, k]
            delta[i, j] = t
        out[i] = new_position[i] - position[i]
    _matrix_to_rotvec(delta, out, 3)


@_njit(cache=True, nogil=True)
def block_state(geometry: Array, angle: float, offset: float, wrist_position: Array, wrist_rotation: Array,
                state: Array) -> None:
    """:meth:`BlockTiltKinematics.state` into the flat state vector (see the module docstring)."""
    c, s = math.cos(angle), math.sin(angle)
    R_o = state[R_O:R_O + 9].reshape(3, 3)
    R_o[0, 0], R_o[0, 1], R_o[0, 2] = c, 0.0, s
    R_o[1, 0], R_o[1, 1], R_o[1, 2] = 0.0, 1.0, 0.0
    R_o[2, 0], R_o[2, 1], R_o[2, 2] = -s, 0.0, c
    R_co = geometry[9:18].reshape(3, 3)
    R_c = state[R_C:R_C + 9].reshape(3, 3)
    R_w = state[R_W:R_W + 9].reshape(3, 3)
    for i in range(3):
        p_o = 0.0
        p_c = 0.0
        p_re = 0.0
        for k in range(3):
            p_o += R_o[i, k] * geometry[3 + k]
            p_c += R_o[i, k] * (geometry[6 + k] + offset * geometry[27 + k])
            p_re += wrist_rotation[i, k] * geometry[24 + k]
        p_o = geometry[i] + p_o
        state[P_O + i] = p_o
        state[P_C + i] = p_o + p_c
        state[P_RE + i] = wrist_position[i] + p_re
        state[P_W + i] = wrist_position[i]
        for j in range(3):
            t = 0.0
            for k in range(3):
                t += R_o[i, k] * R_co[k, j]
            R_c[i, j] = t
            R_w[i, j] = wrist_rotation[i, j]
    R_x = np.empty((3, 3))
    for i in range(3):
        t = 0.0
        for k in range(3):
            t += R_c[k, i] * (state[P_RE + k] - state[P_C + k])
        state[X_AT + i] = t
        for j in range(3):
            t = 0.0
            for k in range(3):
                t += R_c[k, i] * R_w[k, j]
            R_x[i, j] = t
    _matrix_to_rotvec(R_x, state, X_AT + 3)
    for e in range(2):
        for i in range(3):
            t = 0.0
            for k in range(3):
                t += geometry[18 + 3 * e + k] * R_o[i, k]
            state[EDGES + 3 * e + i] = state[P_O + i] + t


@_njit(cache=True, nogil=True)
def contact_wrench(reading: Array, state: Array, geometry: Array, W: Array) -> None:
    """:func:`suction_gym.mechanics.contact.tool_wrench_to_contact` at the state's X, into W (6)."""
    f0, f1, f2 = -reading[0], -reading[1], -reading[2]
    t0, t1, t2 = geometry[24], geometry[25], geometry[26]
    tr0 = -reading[3] - (t1 * f2 - t2 * f1)
    tr1 = -reading[4] - (t2 * f0 - t0 * f2)
    tr2 = -reading[5] - (t0 * f1 - t1 * f0)
    R = np.empty((3, 3))
    x = state[X_AT:X_AT + 6]
    _rotvec_to_matrix(x[3], x[4], x[5], R)
    for i in range(3):
        W[i] = R[i, 0] * f0 + R[i, 1] * f1 + R[i, 2] * f2
    for i in range(3):
        W[3 + i] = R[i, 0] * tr0 + R[i, 1] * tr1 + R[i, 2] * tr2
    W[3] += x[1] * W[2] - x[2] * W[1]
    W[4] += x[2] * W[0] - x[0] * W[2]
    W[5] += x[0] * W[1] - x[1] * W[0]


@_njit(cache=True, nogil=True)
def observe(geometry: Array, angle: float, offset: float, wrist_position: Array, wrist_rotation: Array,
            reading: Array, state: Array, W: Array) -> None:
    """:func:`block_state`, then :func:`contact_wrench` at it: the estimator's prediction in one call."""
    block_state(geometry, angle, offset, wrist_position, wrist_rotation, state)
    contact_wrench(reading, state, geometry, W)


@_njit(cache=True, nogil=True)
def jacobians(state: Array, J_X: Array, J_xi: Array) -> None:
    """:meth:`BlockTiltKinematics.displacement_jacobians` into J_X, J_xi (6, 12 each)."""
    R_c = state[R_C:R_C + 9].reshape(3, 3)
    x = state[X_AT:X_AT + 6]
    M = np.empty((3, 3))
    S = np.empty((3, 3))
    A = np.empty((3, 3))
    B = np.empty((3, 3))
    C = np.empty((3, 3))
    D = np.empty((3, 3))
    Rt = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            Rt[i, j] = R_c[j, i]
    _skew(state[P_RE] - state[P_O], state[P_RE + 1] - state[P_O + 1], state[P_RE + 2] - state[P_O + 2], S)
    _matmul(Rt, S, A)
    _skew(state[P_RE] - state[P_W], state[P_RE + 1] - state[P_W + 1], state[P_RE + 2] - state[P_W + 2], S)
    _matmul(Rt, S, B)
    _left_jacobian_inverse(x[3], x[4], x[5], M)
    _matmul(M, Rt, C)
    _skew(x[0], x[1], x[2], S)
    _matmul(S, Rt, D)
    J_X[:, :] = 0.0
    J_xi[:, :] = 0.0
    for i in range(3):
        for j in range(3):
            J_X[i, j] = -Rt[i, j]
            J_X[i, 3 + j] = A[i, j]
            J_X[i, 6 + j] = Rt[i, j]
            J_X[i, 9 + j] = -B[i, j]
            J_X[3 + i, 3 + j] = -C[i, j]
            J_X[3 + i, 9 + j] = C[i, j]
            J_xi[i, j] = -Rt[i, j]
            J_xi[i, 3 + j] = A[i, j] - D[i, j]
            J_xi[i, 6 + j] = Rt[i, j]
            J_xi[i, 9 + j] = D[i, j] - B[i, j]
            J_xi[3 + i, 3 + j] = -Rt[i, j]
            J_xi[3 + i, 9 + j] = Rt[i, j]


@_njit(cache=True, nogil=True)
def _edge_rows(state: Array, E: Array) -> None:
    """:meth:`BlockTiltKinematics.edge_velocity_rows` into E (5, 6)."""
    ax, ay, az = state[EDGES] - state[P_O], state[EDGES + 1] - state[P_O + 1], state[EDGES + 2] - state[P_O + 2]
    bx, by, bz = state[EDGES + 3] - state[P_O], state[EDGES + 4] - state[P_O + 1], state[EDGES + 5] - state[P_O + 2]
    E[:, :] = 0.0
    E[0, 0], E[0, 4], E[0, 5] = 1.0, az, -ay
    E[1, 1], E[1, 3], E[1, 5] = 1.0, -az, ax
    E[2, 2], E[2, 3], E[2, 4] = 1.0, ay, -ax
    E[3, 0], E[3, 4], E[3, 5] = 1.0, bz, -by
    E[4, 2], E[4, 3], E[4, 4] = 1.0, by, -bx


# ------------------------------------------------------------------ the local cup model
@_njit(cache=True, nogil=True)
def linearise(slope: Array, x: Array, length: float, eig_floor: float, L: Array, G: Array, hessian: Array) -> None:
    """:func:`agents.qp.local_model.linearise` from the model's slope at x: L, G and the Hessian L^T L (6, 6 each)."""
    P = np.empty((3, 3))
    J = np.empty((3, 3))
    _skew(x[0], x[1], x[2], P)
    _left_jacobian_inverse(x[3], x[4], x[5], J)
    H = slope.copy()
    for i in range(6):
        for j in range(3):
            t = 0.0
            for k in range(3):
                t += slope[i, 3 + k] * J[k, j]
            u = 0.0
            for k in range(3):
                u += slope[i, k] * P[k, j]
            H[i, 3 + j] = t - u
    d = np.array([1.0, 1.0, 1.0, 1.0 / length, 1.0 / length, 1.0 / length])
    Hs = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            Hs[i, j] = (H[i, j] + H[j, i]) * (0.5 * (d[i] * d[j]))
    values, vectors = np.linalg.eigh(Hs)
    floor = eig_floor * max(values[5], 1e-12)
    for i in range(6):
        root = math.sqrt(max(values[i], floor))
        for j in range(6):
            L[i, j] = vectors[j, i] * root * (1.0 / d[j])
    for i in range(6):
        for j in range(6):
            t = 0.0
            for k in range(6):
                t += L[k, i] * L[k, j]
            hessian[i, j] = t
    _left_jacobian(x[3], x[4], x[5], J)
    G[:, :] = 0.0
    for i in range(6):
        G[i, i] = 1.0
    for i in range(3):
        for j in range(3):
            t = 0.0
            for k in range(3):
                t += P[i, k] * J[k, j]
            G[i, 3 + j] = t
            G[3 + i, 3 + j] = J[i, j]


# ------------------------------------------------------------------ the two QPs' parameters
@_njit(cache=True, nogil=True)
def estimator_parameters(geometry: Array, state: Array, W: Array, v_r: Array, X_m: Array, L: Array, G: Array,
                         angle: float, offset: float, limit: float, vec: Array, at: IntArray) -> None:
    """Every parameter of the estimation QP (:meth:`agents.qp.estimator.TiltEstimator.update`) into vec.

    ``at``: each parameter's start in vec, in the order of :data:`ESTIMATOR_PARAMETERS`.
    """
    J_X = np.empty((6, 12))
    J_xi = np.empty((6, 12))
    jacobians(state, J_X, J_xi)
    E = np.empty((5, 6))
    _edge_rows(state, E)
    R_o = state[R_O:R_O + 9].reshape(3, 3)
    R_c = state[R_C:R_C + 9].reshape(3, 3)
    column = np.zeros(6)
    for i in range(3):  # -R_c^T (R_o n): the lip moving along the face normal
        t = 0.0
        for k in range(3):
            u = 0.0
            for m in range(3):
                u += R_o[k, m] * geometry[27 + m]
            t += R_c[k, i] * u
        column[i] = -t
    dX = np.empty(6)
    for i in range(6):
        dX[i] = state[X_AT + i] - X_m[i]
    residual = np.empty(6)
    for i in range(6):
        t = 0.0
        for k in range(6):
            t += G[i, k] * dX[k]
        u = 0.0
        for k in range(6):
            u += J_xi[i, 6 + k] * v_r[k]
        residual[i] = t - u
    for i in range(6):
        vec[at[0] + i] = v_r[i]
    _put(vec, at[1], E)
    for j in range(12):
        t = 0.0
        for k in range(6):
            t += J_xi[k, j] * W[k]
        vec[at[2] + j] = (geometry[30] if j == 2 else 0.0) + t
    LJ = np.empty((6, 12))
    _matmul(L, J_xi, LJ)
    _put(vec, at[3], LJ)
    for i in range(6):
        t = 0.0
        u = 0.0
        for k in range(6):
            t += L[i, k] * column[k]
            u += L[i, k] * residual[k]
        vec[at[4] + i] = t
        vec[at[5] + i] = u
    vec[at[6]] = -angle
    vec[at[7]] = -limit - offset
    vec[at[8]] = limit - offset


@_njit(cache=True, nogil=True)
def controller_parameters(state: Array, W: Array, L: Array, slope: Array, weight: float, goal: float,
                          previous: Array, q_dlam: Array, trust: Array, rotation: Array, threshold: float,
                          friction: float, vec: Array, at: IntArray) -> None:
    """Every parameter of the control QP (:meth:`agents.qp.controller.TiltController.set_parameters`) into vec.

    ``weight``: the block's (eq. 6's potential energy row); ``previous``: the last planned forces (12; their
    cup part is replaced by W); ``rotation``: eq. 15's
    linear term (3); ``at``: each parameter's start in vec in the order of :data:`CONTROLLER_PARAMETERS`,
    -1 for one the problem does not have.
    """
    J_X = np.empty((6, 12))
    J_xi = np.empty((6, 12))
    jacobians(state, J_X, J_xi)
    vec[at[0]] = goal
    E = np.empty((5, 6))
    _edge_rows(state, E)
    _put(vec, at[1], E)
    # T_o of eq. 13 (object_wrench_map)
    T = np.zeros((6, 12))
    ax, ay, az = state[EDGES] - state[P_O], state[EDGES + 1] - state[P_O + 1], state[EDGES + 2] - state[P_O + 2]
    bx, by, bz = state[EDGES + 3] - state[P_O], state[EDGES + 4] - state[P_O + 1], state[EDGES + 5] - state[P_O + 2]
    for i in range(3):
        T[i, i] = 1.0
        T[i, 3 + i] = 1.0
    T[3, 1], T[3, 2], T[3, 4], T[3, 5] = -az, ay, -bz, by
    T[4, 0], T[4, 2], T[4, 3], T[4, 5] = az, -ax, bz, -bx
    T[5, 0], T[5, 1], T[5, 3], T[5, 4] = -ay, ax, -by, bx
    R_c = state[R_C:R_C + 9].reshape(3, 3)
    S = np.empty((3, 3))
    _skew(state[P_C] - state[P_O], state[P_C + 1] - state[P_O + 1], state[P_C + 2] - state[P_O + 2], S)
    for i in range(3):
        for j in range(3):
            T[i, 6 + j] = R_c[i, j]
            t = 0.0
            for k in range(3):
                t += S[i, k] * R_c[k, j]
            T[3 + i, 6 + j] = t
            T[3 + i, 9 + j] = R_c[i, j]
    _put(vec, at[2], T)
    M = np.empty((6, 12))
    _matmul(slope, J_X, M)
    _put(vec, at[3], M)
    if at[4] >= 0:
        _put(vec, at[4], J_X)
        for i in range(6):
            vec[at[5] + i] = trust[i]
    for j in range(12):
        vec[at[6] + j] = J_xi[5, j]
    for i in range(6):
        vec[at[7] + i] = W[i]
    for j in range(12):
        t = 0.0
        for k in range(6):
            t += J_xi[k, j] * W[k]
        vec[at[8] + j] = (weight if j == 2 else 0.0) + t
    _matmul(L, J_xi, M)
    _put(vec, at[9], M)
    for i in range(3):
        vec[at[10] + i] = rotation[i]
    for i in range(12):
        vec[at[11] + i] = q_dlam[i] * (W[i - 6] if i >= 6 else previous[i])
    vec[at[12]] = threshold
    vec[at[13]] = friction
    if at[14] >= 0:
        vec[at[14]] = 0.0


@_njit(cache=True, nogil=True)
def all_finite(x: Array) -> bool:
    """Whether every entry of x is finite (``np.all(np.isfinite(x))`` in one call)."""
    for value in x:
        if not math.isfinite(value):
            return False
    return True


@_njit(cache=True, nogil=True)
def unit_action(velocity: Array, scale: Array, out: Array) -> None:
    """The wrist's twist over the action scale, clipped to [-1, 1], into out (float32, as ``np.clip`` and astype)."""
    for i in range(6):
        out[i] = min(max(velocity[6 + i] / scale[i], -1.0), 1.0)


# ------------------------------------------------------------------ the QP data
@_njit(cache=True, nogil=True)
def qp_matrices(data: Array, indices: IntArray, indptr: IntArray, vec: Array, target: IntArray, flat: IntArray,
                P: Array, q: Array, A: Array, b: Array, upper: Array, lower: Array, n_eq: int) -> None:
    """The sparse map (CSR) from the parameter vector into the dense QP data, then DAQP's bounds.

    Row r of the map goes to entry ``flat[r]`` of the flat P (``target[r]`` 0, column-major), q (1),
    the flat row-major A (2) or b (3), as :meth:`agents.qp.fast_qp.CompiledQP.matrices` scatters it.
    """
    for r in range(indptr.size - 1):
        t = 0.0
        for k in range(indptr[r], indptr[r + 1]):
            t += data[k] * vec[indices[k]]
        which = target[r]
        if which == 0:
            P[flat[r]] = t
        elif which == 1:
            q[flat[r]] = t
        elif which == 2:
            A[flat[r]] = t
        else:
            b[flat[r]] = t
    for i in range(b.size):
        lower[i] = -b[i]
        if i < n_eq:
            upper[i] = -b[i]
