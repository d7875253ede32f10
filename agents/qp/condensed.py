"""The two QPs of the suction cup's step, condensed: their equalities eliminated by substitution, solved small.

cvxpy's canonical form hands DAQP the estimation QP with 19 variables and 17 equalities,
the control QP with 33 (35 with the soft cones' slacks) and 28, nearly all of DAQP's time
spent setting up (factorising) problems that carry the auxiliary variables of the sums of
squares and the equalities that fix most of the variables. The structure removes them:

* **estimation** (:mod:`agents.qp.estimator`): ``v_r`` is the measured wrist twist and
  the pivot edge's five independent rows leave the block one motion, the tilt about the
  edge: ``v_o = n t`` with ``n`` the edge rows' null vector. What is left is a strictly
  convex QP in ``(t, offset_rate)`` with a lower bound on ``t`` (the block does not rotate
  into the table) and the offset's box: :func:`estimation_solve` solves it exactly (the
  lowest objective among the six faces' minimisers that are feasible), no DAQP call.
* **control** (:mod:`agents.qp.controller`): eq. 1 and eq. 11 fix ``v_o`` (the tilt rate
  along the same null vector), eq. 14 gives the cup's wrench from ``v_r``, and eq. 13
  gives the edge forces from the cup's wrench up to the force along the edge
  (``sigma``), with one equality left on ``v_r`` (the moments about the edge balance).
  DAQP then sees ``z = (v_r, slacks, sigma)``: 7 (9) variables, eq. 12's and the slacks'
  bounds as simple bounds, eq. 11's torsion and the moment balance as its only
  equalities, the two-sided displacement bound as one row each (:func:`control_condense`,
  :func:`control_expand`).

Both read the parameters from the compiled problem's parameter vector, where the step's
kernels (or :meth:`agents.qp.fast_qp.CompiledQP.set`, in the controller's retries) wrote
them, so every retry solves its own problem condensed. The formulas are the problems'
as :mod:`agents.qp.estimator` and :mod:`agents.qp.controller` write them in cvxpy;
:func:`estimation_signature` and :func:`control_signature` say which problems they are
written for (the same variables, parameters and constraints), and the step checks the
first condensed solve of each problem against DAQP on the full problem
(:class:`CondensedControl`). Where the structure degenerates (a null vector without a
tilt component, the pivot edge's ends on one point, not a finite number) the full problem
is solved as before.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import daqp
import numpy as np

from agents.qp import fast_qp, jit
from agents.qp import step_kernels as sk
from agents.qp.fast_qp import _DAQP_OK, _INFINITY, QPResult
from agents.qp.jit import Array, IntArray
from agents.qp.jit import njit as _njit

#: The estimation QP's variables, parameters (name: shape) and constraint count this module is written for.
ESTIMATION_STRUCTURE = ({"v": (12,), "offset_rate": ()},
                        {"v_r": (6,), "edge_rows": (5, 6), "linear_cost": (12,), "L_Jxi": (6, 12),
                         "L_offset_column": (6,), "L_residual": (6,), "min_tilt_rate": (), "offset_low": (),
                         "offset_high": ()}, 5)
#: The control QP's parameters (name: shape) this module is written for (the optional ones may be absent).
CONTROL_PARAMETERS = {"edge_rows": (5, 6), "goal": (), "T_o": (6, 12), "K_JX": (6, 12), "W": (6,),
                      "linear_cost": (12,), "L_JX": (6, 12), "rotation_linear": (3,),
                      "force_change_linear": (12,), "normal_threshold": (), "torsion_row": (12,), "friction": ()}
CONTROL_OPTIONAL = {"cone_slack_max": (), "J_X": (6, 12), "displacement_step": (6,)}


# ------------------------------------------------------------------ small linear algebra
@_njit(cache=True, nogil=True)
def _det(M: Array) -> float:
    """Determinant of a small square matrix (overwritten), by elimination with partial pivoting."""
    n = M.shape[0]
    det = 1.0
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(M[r, c]) > abs(M[p, c]):
                p = r
        if M[p, c] == 0.0:
            return 0.0
        if p != c:
            for j in range(n):
                M[c, j], M[p, j] = M[p, j], M[c, j]
            det = -det
        det *= M[c, c]
        for r in range(c + 1, n):
            factor = M[r, c] / M[c, c]
            for j in range(c + 1, n):
                M[r, j] -= factor * M[c, j]
    return det


@_njit(cache=True, nogil=True)
def edge_null_vector(E: Array, n: Array) -> bool:
    """The unit null vector n (6) of the five edge rows E (5, 6), its tilt component n[4] positive.

    The generalised cross product (each entry the signed minor without its column). False when
    the rows are dependent or the null vector has no tilt component (the tilt cannot be set).
    """
    M = np.empty((5, 5))
    norm = 0.0
    for j in range(6):
        for r in range(5):
            c = 0
            for k in range(6):
                if k != j:
                    M[r, c] = E[r, k]
                    c += 1
        n[j] = (1.0 if j % 2 == 0 else -1.0) * _det(M)
        norm += n[j] * n[j]
    norm = math.sqrt(norm)
    if not norm > 0.0 or not math.isfinite(norm):
        return False
    scale = (1.0 if n[4] > 0.0 else -1.0) / norm
    for j in range(6):
        n[j] *= scale
    return n[4] > 1e-9


@_njit(cache=True, nogil=True)
def _matrix(vec: Array, at: int, rows: int, cols: int) -> Array:
    """A (rows, cols) parameter read from the parameter vector (column-major, cvxpy's layout)."""
    M = np.empty((rows, cols))
    for j in range(cols):
        for i in range(rows):
            M[i, j] = vec[at + i + rows * j]
    return M


# ------------------------------------------------------------------ the estimation QP
@_njit(cache=True, nogil=True)
def estimation_solve(vec: Array, at: IntArray, q_v: Array, offset_weight: float, x: Array) -> bool:
    """The estimation QP (:class:`agents.qp.estimator.TiltEstimator`), condensed and solved exactly.

    ``vec``, ``at``: the problem's parameter vector and each parameter's start in it, in the order of
    :data:`agents.qp.step_kernels.ESTIMATOR_PARAMETERS`; ``q_v``: eq. 7's diagonal (12);
    ``offset_weight``: the offset's regularisation. Writes ``x``: v (12), offset_rate, the objective.
    False (x untouched) when the problem degenerates (see the module docstring): solve the full one.
    """
    E = _matrix(vec, at[1], 5, 6)
    n = np.empty(6)
    if not edge_null_vector(E, n):
        return False
    v_r = vec[at[0]:at[0] + 6]
    lin = vec[at[2]:at[2] + 12]
    LJ = _matrix(vec, at[3], 6, 12)
    Lc = vec[at[4]:at[4] + 6]
    Ld = vec[at[5]:at[5] + 6]
    t_min = vec[at[6]] / n[4]
    low, high = vec[at[7]], vec[at[8]]
    if not low <= high:
        return False
    # the cost in (t, d): 0.5 [t d] H [t d]^T + g [t d]^T + constant
    a = np.empty(6)
    r = np.empty(6)
    for i in range(6):
        s = 0.0
        u = 0.0
        for j in range(6):
            s += LJ[i, j] * n[j]
            u += LJ[i, 6 + j] * v_r[j]
        a[i] = s
        r[i] = u + Ld[i]
    h11 = 0.0
    h12 = 0.0
    h22 = 2.0 * offset_weight
    g1 = 0.0
    g2 = 0.0
    for i in range(6):
        h11 += a[i] * a[i] + 2.0 * q_v[i] * n[i] * n[i]
        h12 += a[i] * Lc[i]
        h22 += Lc[i] * Lc[i]
        g1 += lin[i] * n[i] + a[i] * r[i]
        g2 += Lc[i] * r[i]
    det = h11 * h22 - h12 * h12
    if not (det > 0.0 and h11 > 0.0 and h22 > 0.0) or not math.isfinite(det + g1 + g2 + t_min + low + high):
        return False
    best = np.inf
    best_t = 0.0
    best_d = 0.0
    for face in range(6):  # t free or at its bound; d free, at low or at high
        t = 0.0
        d = 0.0
        t_fixed = face >= 3
        d_face = face % 3
        if not t_fixed and d_face == 0:
            t = (h12 * g2 - h22 * g1) / det
            d = (h12 * g1 - h11 * g2) / det
        else:
            if d_face == 1:
                d = low
            elif d_face == 2:
                d = high
            if t_fixed:
                t = t_min
                if d_face == 0:
                    d = -(g2 + h12 * t) / h22
            else:
                t = -(g1 + h12 * d) / h11
        if t < t_min or d < low or d > high:
            continue
        value = 0.5 * h11 * t * t + h12 * t * d + 0.5 * h22 * d * d + g1 * t + g2 * d
        if value < best:
            best, best_t, best_d = value, t, d
    constant = 0.0
    for i in range(6):
        constant += lin[6 + i] * v_r[i] + q_v[6 + i] * v_r[i] * v_r[i] + 0.5 * r[i] * r[i]
    for j in range(6):
        x[j] = n[j] * best_t
        x[6 + j] = v_r[j]
    x[12] = best_d
    x[13] = best + constant
    return True


#: The estimation step's buffer (:func:`estimation_step`): the predicted state (STATE_SIZE), its wrench (6), the
#: wrist's twist (6), eq. 7's diagonal (12), angle, offset, the offset's limit, the largest angle, the offset's
#: regularisation, the largest change of the angle per step (inf: none), then the solution (14, as
#: :func:`estimation_solve` writes it).
STEP_STATE, STEP_W, STEP_VR, STEP_QV, STEP_SCALARS, STEP_X = 0, sk.STATE_SIZE, sk.STATE_SIZE + 6, sk.STATE_SIZE + 12, \
    sk.STATE_SIZE + 24, sk.STATE_SIZE + 30
STEP_SIZE = STEP_X + 14


@_njit(cache=True, nogil=True)
def estimation_step(geometry: Array, buf: Array, X_m: Array, LG: Array, vec: Array, at: IntArray,
                    wrist_position: Array, wrist_rotation: Array, reading: Array, final: Array) -> bool:
    """One estimation step after the cup model's queries, in one call: the estimation QP's parameters
    (:func:`agents.qp.step_kernels.estimator_parameters`), its exact solve (:func:`estimation_solve`), the new
    angle and offset (the rate and both clipped as :meth:`agents.qp.estimator.TiltEstimator.update` clips them,
    into the buffer's scalars) and the state there (:func:`agents.qp.step_kernels.observe`, into ``final``:
    state, wrench).

    ``buf``: see :data:`STEP_SIZE`; ``LG``: the linearisation's L and G (``LG[0]``, ``LG[1]``). False when the
    condensed problem degenerates: the parameters are written, the angle and offset unchanged (solve in full).
    """
    state = buf[STEP_STATE:STEP_W]
    scalars = buf[STEP_SCALARS:STEP_X]
    angle, offset, limit = scalars[0], scalars[1], scalars[2]
    sk.estimator_parameters(geometry, state, buf[STEP_W:STEP_VR], buf[STEP_VR:STEP_QV], X_m, LG[0], LG[1], angle,
                           offset, limit, vec, at)
    x = buf[STEP_X:STEP_SIZE]
    if not estimation_solve(vec, at, buf[STEP_QV:STEP_SCALARS], scalars[4], x):
        return False
    rate = min(max(x[4], -scalars[5]), scalars[5])
    angle = min(max(angle + rate, 0.0), scalars[3])
    offset = min(max(offset + x[12], -limit), limit)
    scalars[0], scalars[1] = angle, offset
    sk.observe(geometry, angle, offset, wrist_position, wrist_rotation, reading, final[:sk.STATE_SIZE],
              final[sk.STATE_SIZE:])
    return True


def estimation_signature(problem: Any) -> tuple[Any, ...]:
    """What :func:`estimation_solve` needs to know of the estimation problem: variables, parameters, constraints."""
    return ({v.name(): v.shape for v in problem.variables()}, {p.name(): p.shape for p in problem.parameters()},
            len(problem.constraints))


# ------------------------------------------------------------------ the control QP
@_njit(cache=True, nogil=True)
def _cross_matrix(e: Array, M: Array) -> None:
    M[0, 0], M[0, 1], M[0, 2] = 0.0, -e[2], e[1]
    M[1, 0], M[1, 1], M[1, 2] = e[2], 0.0, -e[0]
    M[2, 0], M[2, 1], M[2, 2] = -e[1], e[0], 0.0


@_njit(cache=True, nogil=True)
def work_views(work: Array, nx: int, nz: int, rows: int, ms: int) -> tuple[Array, ...]:
    """The condensed control QP's arrays as views of one work vector (see :func:`control_condense`).

    (x0, Z, H, f, A, upper, lower, P, q, x): x0 (nx), Z (nx, nz), DAQP's H (nz, nz), f (nz), A (rows, nz)
    and bounds (ms + rows), the full problem's Hessian P (nx, nx) and linear cost q (nx) over x, and x.
    """
    sizes = (nx, nx * nz, nz * nz, nz, rows * nz, ms + rows, ms + rows, nx * nx, nx, nx)
    out = []
    start = 0
    for size in sizes:
        out.append(work[start:start + size])
        start += size
    return (out[0], out[1].reshape(nx, nz), out[2].reshape(nz, nz), out[3], out[4].reshape(rows, nz), out[5],
            out[6], out[7].reshape(nx, nx), out[8], out[9])


def work_size(nx: int, nz: int, rows: int, ms: int) -> int:
    """The length of :func:`work_views`' work vector."""
    return nx + nx * nz + nz * nz + nz + rows * nz + 2 * (ms + rows) + nx * nx + 2 * nx


#: The constant vector of :func:`control_condense`: gravity (6), the cones' directions (8 x 2, row-major), eq. 17's
#: q_v (12), the forces' summed diagonal (12), w_rot, follow, eq. 12's bound (6), the slacks' weight (NaN: none), the
#: push limit (NaN: none), fixed torsion (0/1), planar wrist (0/1), the seal's row count, its rows (k x 6) and bounds.
CONST_SEAL = 59


@_njit(cache=True, nogil=True)
def control_condense(vec: Array, at: IntArray, const: Array, work: Array, rows: int) -> bool:
    """The control QP (:class:`agents.qp.controller.TiltController`) condensed to DAQP's data over z.

    ``vec``, ``at``: the problem's parameter vector and the parameters' starts in the order of
    :data:`agents.qp.step_kernels.CONTROLLER_PARAMETERS` (-1: absent); ``const``: the problem's constants
    (:data:`CONST_SEAL`); ``work``: the arrays :func:`work_views` cuts from it; ``rows``: DAQP's general rows.
    One call, few arguments: numba's dispatch costs per argument.
    """
    ns = 2 if at[14] >= 0 else 0
    nx = 24 + ns
    nz = 7 + ns
    x0, Z, H, f, A, upper, lower, P, q, _ = work_views(work, nx, nz, rows, 6 + ns)
    k = int(const[58])
    seal_A = const[CONST_SEAL:CONST_SEAL + 6 * k].reshape(k, 6)
    seal_b = const[CONST_SEAL + 6 * k:CONST_SEAL + 7 * k]
    return _condense(vec, at, const[0:6], const[6:22].reshape(8, 2), seal_A, seal_b, const[22:34], const[34:46],
                     const[46], const[47], const[48:54], const[54], const[55], const[56] != 0.0, const[57] != 0.0,
                     x0, Z, H, f, A, upper, lower, P, q)


@_njit(cache=True, nogil=True)
def _condense(vec: Array, at: IntArray, gravity: Array, directions: Array, seal_A: Array, seal_b: Array,
              q_v: Array, q_lam: Array, w_rot: float, follow: float, bound: Array, slack_weight: float,
              max_push: float, fixed_torsion: bool, planar: bool, x0: Array, Z: Array, H: Array, f: Array,
              A: Array, upper: Array, lower: Array, P: Array, q: Array) -> bool:
    """:func:`control_condense` on its unpacked arguments.

    ``q_lam``: eq. 16's and eq. 17's diagonals on the forces, summed; ``bound``: eq. 12's;
    ``slack_weight`` and ``max_push``: NaN when the problem has no soft cones, no push limit.
    z = (v_r (6), the cones' slacks (0 or 2), sigma); x = (v, lambda, slacks) = x0 + Z z. Writes the
    full problem's Hessian and linear cost over x (``P``, ``q``), DAQP's H, f, A and bounds (its simple
    bounds first: v_r's and the slacks'). False when the structure degenerates (solve the full problem).
    """
    ns = 2 if at[14] >= 0 else 0
    nx = 24 + ns
    nz = 7 + ns
    E = _matrix(vec, at[1], 5, 6)
    n = np.empty(6)
    if not edge_null_vector(E, n):
        return False
    goal = vec[at[0]]
    T = _matrix(vec, at[2], 6, 12)
    KJ = _matrix(vec, at[3], 6, 12)
    W = vec[at[7]:at[7] + 6]
    x0[:] = 0.0
    Z[:, :] = 0.0
    tau = goal / n[4]
    for j in range(6):
        x0[j] = n[j] * tau  # eq. 1 and eq. 11: v_o
        Z[6 + j, j] = 1.0  # v_r = z[0:6]
    # eq. 14: W_c = K J_X v + W = c_W + K J_X,r v_r
    for i in range(6):
        s = W[i]
        for j in range(6):
            s += KJ[i, j] * x0[j]
        x0[18 + i] = s
        for j in range(6):
            Z[18 + i, j] = KJ[i, 6 + j]
    # eq. 13: T_e lam_e + T_c W_c + G = 0, T_e = [[I, I], [[a]x, [b]x]]: h = T_c W_c + G = h0 + Hh v_r
    h0 = np.empty(6)
    Hh = np.zeros((6, 6))
    for i in range(6):
        s = gravity[i]
        for k in range(6):
            s += T[i, 6 + k] * x0[18 + k]
        h0[i] = s
        for j in range(6):
            u = 0.0
            for k in range(6):
                u += T[i, 6 + k] * Z[18 + k, j]
            Hh[i, j] = u
    a = np.array([T[5, 1], T[3, 2], T[4, 0]])
    b = np.array([T[5, 4], T[3, 5], T[4, 3]])
    e = a - b
    ee = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
    if not ee > 1e-18 or not math.isfinite(ee):
        return False
    norm_e = math.sqrt(ee)
    unit = e / norm_e
    # e x f1 = r, r = -h_m + b x h_f (affine in v_r); f1 = (r x e) / |e|^2 + sigma e/|e|, f2 = -h_f - f1
    Bx = np.empty((3, 3))
    Ex = np.empty((3, 3))
    _cross_matrix(b, Bx)
    _cross_matrix(e, Ex)
    r0 = np.empty(3)
    R = np.empty((3, 6))
    for i in range(3):
        s = -h0[3 + i]
        for k in range(3):
            s += Bx[i, k] * h0[k]
        r0[i] = s
        for j in range(6):
            u = -Hh[3 + i, j]
            for k in range(3):
                u += Bx[i, k] * Hh[k, j]
            R[i, j] = u
    sigma = 6 + ns
    for i in range(3):
        s = 0.0
        for k in range(3):
            s -= Ex[i, k] * r0[k]
        x0[12 + i] = s / ee
        x0[15 + i] = -h0[i] - x0[12 + i]
        for j in range(6):
            u = 0.0
            for k in range(3):
                u -= Ex[i, k] * R[k, j]
            Z[12 + i, j] = u / ee
            Z[15 + i, j] = -Hh[i, j] - Z[12 + i, j]
        Z[12 + i, sigma] = unit[i]
        Z[15 + i, sigma] = -unit[i]
    for k in range(ns):
        Z[24 + k, 6 + k] = 1.0
    # the cost over x: v's, lambda's, the slacks'
    LJ = _matrix(vec, at[9], 6, 12)
    P[:, :] = 0.0
    q[:] = 0.0
    for i in range(12):
        for j in range(12):
            s = 0.0
            for k in range(6):
                s += LJ[k, i] * LJ[k, j]
            P[i, j] = s
        P[i, i] += 2.0 * q_v[i]
        q[i] = vec[at[8] + i]
        P[12 + i, 12 + i] = 2.0 * q_lam[i]
        q[12 + i] = -2.0 * vec[at[11] + i]
    for i in range(3):  # eq. 15: w_rot |v[9:12] - follow v[3:6]|^2 - 2 rot . (v[9:12] - follow v[3:6])
        P[9 + i, 9 + i] += 2.0 * w_rot
        P[3 + i, 3 + i] += 2.0 * w_rot * follow * follow
        P[9 + i, 3 + i] -= 2.0 * w_rot * follow
        P[3 + i, 9 + i] -= 2.0 * w_rot * follow
        q[9 + i] -= 2.0 * vec[at[10] + i]
        q[3 + i] += 2.0 * follow * vec[at[10] + i]
    for k in range(ns):
        P[24 + k, 24 + k] = 2e-6
        q[24 + k] = slack_weight
    # H = Z^T P Z, f = Z^T (P x0 + q), on the structure: Z's v rows are (0; I 0), P is diagonal past v's block
    for i in range(6):
        t = q[6 + i]
        for k in range(6):
            t += P[6 + i, k] * x0[k]  # x0's v_r is 0
        f[i] = t
        for j in range(nz):
            H[i, j] = P[6 + i, 6 + j] if j < 6 else 0.0
    for i in range(6, nz):
        f[i] = 0.0
        for j in range(nz):
            H[i, j] = 0.0
    for k in range(12, nx):
        d = P[k, k]
        g = d * x0[k] + q[k]
        for i in range(nz):
            zi = Z[k, i]
            if zi != 0.0:
                f[i] += zi * g
                for j in range(i, nz):
                    H[i, j] += zi * d * Z[k, j]
    for i in range(nz):
        for j in range(i):
            H[i, j] = H[j, i]
    # simple bounds: eq. 12 on v_r, the slacks within [0, max]
    for j in range(6):
        upper[j] = bound[j]
        lower[j] = -bound[j]
    for k in range(ns):
        upper[6 + k] = vec[at[14]]
        lower[6 + k] = 0.0
    ms = 6 + ns
    row = np.zeros(nx)
    count = 0
    # the equalities: the moments about the edge balance (e . r = 0), eq. 11's torsion, the planar wrist
    for j in range(nz):
        A[count, j] = 0.0
    for j in range(6):
        s = 0.0
        for k in range(3):
            s += unit[k] * R[k, j]
        A[count, j] = s
    s = 0.0
    for k in range(3):
        s += unit[k] * r0[k]
    upper[ms + count] = -s
    lower[ms + count] = -s
    count += 1
    if fixed_torsion:
        row[:] = 0.0
        for j in range(12):
            row[j] = vec[at[6] + j]
        count = _put_row(row, Z, x0, 0.0, 0.0, A, upper, lower, ms, count)
    if planar:
        for j in (7, 9, 11):
            row[:] = 0.0
            row[j] = 1.0
            count = _put_row(row, Z, x0, 0.0, 0.0, A, upper, lower, ms, count)
    # eq. 9: the cones (mu f_z + slack >= d . (f_x, f_y)), eq. 10: the thresholds
    mu = vec[at[13]]
    for end in range(2):
        for d in range(directions.shape[0]):
            row[:] = 0.0
            row[12 + 3 * end + 2] = mu
            row[12 + 3 * end] = -directions[d, 0]
            row[12 + 3 * end + 1] = -directions[d, 1]
            if ns:
                row[24 + end] = 1.0
            count = _put_row(row, Z, x0, 0.0, _INFINITY, A, upper, lower, ms, count)
    threshold = vec[at[12]]
    for end in range(2):
        row[:] = 0.0
        row[12 + 3 * end + 2] = 1.0
        count = _put_row(row, Z, x0, threshold, _INFINITY, A, upper, lower, ms, count)
    # eq. 8: the seal's limits on W_c
    for i in range(seal_A.shape[0]):
        row[:] = 0.0
        for j in range(6):
            row[18 + j] = seal_A[i, j]
        count = _put_row(row, Z, x0, -_INFINITY, seal_b[i], A, upper, lower, ms, count)
    if at[4] >= 0:  # the local model's neighbourhood: |J_X v| <= trust, one two-sided row each
        JX = _matrix(vec, at[4], 6, 12)
        for i in range(6):
            row[:] = 0.0
            for j in range(12):
                row[j] = JX[i, j]
            trust = vec[at[5] + i]
            count = _put_row(row, Z, x0, -trust, trust, A, upper, lower, ms, count)
    if math.isfinite(max_push):
        row[:] = 0.0
        row[20] = 1.0
        count = _put_row(row, Z, x0, -_INFINITY, max_push, A, upper, lower, ms, count)
    for k in range(count, A.shape[0]):  # unused rows (none when the sizes are the problem's)
        A[k, :] = 0.0
        upper[ms + k] = _INFINITY
        lower[ms + k] = -_INFINITY
    total = 0.0
    for i in range(nz):
        total += f[i]
        for j in range(nz):
            total += H[i, j]
    return math.isfinite(total)


@_njit(cache=True, nogil=True)
def _put_row(row: Array, Z: Array, x0: Array, low: float, high: float, A: Array, upper: Array, lower: Array,
             ms: int, count: int) -> int:
    """The constraint ``low <= row . x <= high`` over z as A's row ``count``; returns the next row."""
    for j in range(Z.shape[1]):
        A[count, j] = 0.0
    s = 0.0
    for k in range(row.size):  # the rows are sparse: most of x's entries are 0 in them
        r = row[k]
        if r != 0.0:
            s += r * x0[k]
            for j in range(Z.shape[1]):
                A[count, j] += r * Z[k, j]
    upper[ms + count] = high - s
    lower[ms + count] = low - s
    return count + 1


@_njit(cache=True, nogil=True)
def control_expand(z: Array, x0: Array, Z: Array, P: Array, q: Array, x: Array) -> float:
    """x = x0 + Z z (v, lambda, slacks) and the full problem's objective ``0.5 x^T P x + q^T x`` there."""
    for i in range(x0.size):
        s = x0[i]
        for j in range(z.size):
            s += Z[i, j] * z[j]
        x[i] = s
    value = 0.0
    for i in range(x0.size):
        s = 0.5 * P[i, i] * x[i]
        for j in range(i + 1, x0.size):
            s += P[i, j] * x[j]
        value += x[i] * (s + q[i])
    return value


def control_rows(config: Any, n_seal: int) -> tuple[int, int]:
    """(equality rows, all general rows) of the condensed control QP for a controller config."""
    n_eq = 1 + int(config.fixed_torsion) + 3 * int(config.planar_wrist)
    rows = n_eq + 16 + 2 + n_seal + (6 if config.displacement_step is not None else 0)
    return n_eq, rows + int(config.max_push_force is not None)


def control_signature(problem: Any) -> tuple[Any, ...]:
    """The control problem's variables and parameters (name: shape)."""
    return ({v.name(): v.shape for v in problem.variables()}, {p.name(): p.shape for p in problem.parameters()})


class CondensedControl:
    """The control QP's condensed DAQP solve (:func:`control_condense`) for one :class:`TiltController`.

    Installed on the controller's compiled problem (:meth:`agents.qp.fast_qp.CompiledQP.solve_daqp` calls
    :meth:`solve`), so the controller's retries solve condensed too. Its first solve is checked against
    DAQP on the full problem (the solutions within 1e-7 of their scale); a disagreement turns it off.
    """

    def __init__(self, controller: Any, at: IntArray) -> None:
        from suction_gym.mechanics.contact import octagon_directions

        c = controller.config
        self.at = at
        self.n_slack = 2 if controller.p_slack_max is not None else 0
        nz = 7 + self.n_slack
        nx = 24 + self.n_slack
        seal = controller.seal_rows
        self.n_eq, rows = control_rows(c, seal[0].shape[0])
        w_edge, w_force, w_torque = c.force_change_weight
        r_edge, r_force, r_torque = c.force_weight
        r_lin, r_ang = c.velocity_weight
        seal_A, seal_b = (np.asarray(part, dtype=np.float64) for part in seal)
        self.const = np.concatenate([
            controller.kin.gravity_wrench(), np.ravel(octagon_directions()),
            [1e-4] * 6 + [r_lin] * 3 + [r_ang] * 3,
            [w_edge + r_edge] * 6 + [w_force + r_force] * 3 + [w_torque + r_torque] * 3,
            [c.rotation_weight, c.rotation_follow], np.asarray(controller.velocity_bound, dtype=np.float64),
            [np.nan if c.cone_slack_weight is None else c.cone_slack_weight,
             np.nan if c.max_push_force is None else c.max_push_force, float(c.fixed_torsion), float(c.planar_wrist),
             seal_A.shape[0]], np.ravel(seal_A), seal_b]).astype(np.float64)
        assert self.const.size == CONST_SEAL + 7 * seal_A.shape[0]
        ms = 6 + self.n_slack
        self.rows = rows
        self.work = np.zeros(work_size(nx, nz, rows, ms))
        (self.x0, self.Z, self.H, self.f, self.A, self.upper, self.lower, self.P, self.q,
         self.x) = work_views(self.work, nx, nz, rows, ms)
        self.sense = np.zeros(ms + rows, dtype=np.int32)
        self.sense[ms:ms + self.n_eq] = 5
        self.views = [("v", slice(0, 12)), ("lambda", slice(12, 24))]
        if self.n_slack:
            self.views.append(("cone_slack", slice(24, 26)))
        #: None until the first solve is checked against the full problem; then whether they agreed
        self.checked: bool | None = None
        self.condensed_solves = 0

    def daqp_problem(self) -> tuple[Any, ...]:
        """``daqp.solve``'s arguments for the last condensed problem (views)."""
        return self.H, self.f, self.A, self.upper, self.lower, self.sense

    def solve(self, qp: Any) -> QPResult | None:
        """The condensed solve of ``qp``'s current parameters, or None (then ``qp`` solves the full problem)."""
        if self.checked is False:
            return None
        start = time.perf_counter()
        if not control_condense(qp.parameter_vector, self.at, self.const, self.work, self.rows):
            return None
        z, _, flag, info = daqp.solve(self.H, self.f, self.A, self.upper, self.lower, self.sense)
        ok = flag in _DAQP_OK
        objective = float("nan")
        if ok:
            objective = control_expand(z, self.x0, self.Z, self.P, self.q, self.x)
            ok = math.isfinite(objective)
        elapsed = time.perf_counter() - start
        if self.checked is None and not self._agrees(qp, ok):
            return None
        self.condensed_solves += 1
        x = self.x.copy() if ok else None
        return QPResult(
            values={name: x[part] for name, part in self.views} if x is not None else None,
            status="optimal" if ok else f"daqp_exitflag_{flag}", ok=ok, backend="daqp", solve_time=elapsed,
            solver_time=float(info["solve_time"]) + float(info["setup_time"]), objective=objective,
            info={"iterations": float(info["iterations"])})

    def _agrees(self, qp: Any, ok: bool) -> bool:
        """The first solve against DAQP on the full problem: the same status and, solved, the same (v, lambda)."""
        full = qp.solve_daqp(condensed=False)
        agree = full.ok == ok
        if agree and ok:
            for name, part in self.views:
                want = full.values[name]
                scale = max(1.0, float(np.max(np.abs(want))))
                agree = agree and float(np.max(np.abs(self.x[part] - want))) <= 1e-7 * scale
        self.checked = agree
        if not agree:
            warnings.warn("the condensed control QP disagrees with the full one on its first solve: the full problem "
                          "is solved from now on (agents/qp/condensed.py is written for another problem)", stacklevel=3)
        return agree


# the kernels above inline the step's kernels and the solver's constants
jit.guard_cache(__name__, sk, fast_qp, jit)
