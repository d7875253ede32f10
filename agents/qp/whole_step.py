"""The suction cup QP agent's whole step, from the observation to the unit action, in one compiled call.

:class:`agents.qp.fused_step.FusedCupStep` makes one step of a dozen kernel calls with Python
between them (the wrist's twist, the state, the cup model's two query kernels behind their
wrappers, the linearisation, the one-call estimation step, the control QP's parameters, its
condensing, DAQP, the expansion, the unit action) and builds the estimate's, the plan's and
the results' objects. numba's dispatch costs per call and per argument (the query kernels take
15 and 17), so the calls and the objects, not the arithmetic, were most of ``act()``
(``docs/qp_speed.md``).

Here the common step, the first control problem feasible, is one call, :func:`step`, on seven
arrays (the observation, one float buffer, one integer buffer, the two QPs' parameter vectors,
the condensed control QP's work vector, the action):

* :func:`prepare`: the wrist's rotation, the F/T reading less its tare, the table believed
  off, the wrist's twist, the predicted state and wrench, the cup model's ``stiffness`` and
  ``displacement`` queries (its own kernels, called without dispatch), the linearisation, the
  estimation step (:func:`agents.qp.condensed.estimation_step`), eq. 1's goal and eq. 10's
  threshold, the control QP's parameters and its condensed DAQP data;
* :func:`solve_daqp`: DAQP's C ``daqp_quadprog`` on them, as ``daqp.solve`` calls it (linked by
  name from the extension module Python loaded, on the structs of daqp
  :data:`DAQP_LAYOUT_VERSION`; with another release :func:`prepare`, ``daqp.solve`` from Python
  and :func:`finish` are three calls);
* :func:`finish`: the solution expanded back to ``(v, lambda)``, its objective, the unit action,
  the wrist pose and forces kept for the next step, the step's results in one piece.

These are the functions the step calls, in the same order on the same numbers: the actions,
estimates and plans are the per-call step's bit for bit (``tests/test_whole_step.py``). The
buffers' layout is built once per cup model and QP pair by :class:`WholeStepBuffers`; the
estimator's and the controller's state (angle, offset, believed table, last forces) are
written into the float buffer before each call and read back after it, so they stay the
objects' own. Anything else returns a code: a first control problem DAQP does not solve (the
controller's retries) or a degenerate one goes on from the plan with the step's estimate
(:meth:`agents.qp.fused_step.FusedCupStep.plan`); a query that is not finite or a degenerate
estimation problem is taken by the per-call step from its start, on the same state (nothing of
the attempt kept).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agents.qp import condensed, cup_kernels, jit, local_model
from agents.qp import step_kernels as sk
from agents.qp.jit import COMPILED, Array, IntArray
from agents.qp.jit import njit as _njit
from agents.qp.local_model import EIG_FLOOR, LENGTH

#: :func:`prepare`'s and :func:`step`'s codes: the data are ready for DAQP (:func:`step`: the step is done), or
#: why the per-call step must take this step (from its start, or, estimated, from the plan: the last three).
READY, STIFFNESS_FAILED, DISPLACEMENT_FAILED, ESTIMATION_DEGENERATE, CONTROL_DEGENERATE, NOT_SOLVED, \
    NOT_FINITE = range(7)
#: the daqp release whose C structs :func:`step` lays out (DAQPProblem, DAQPResult; its settings come from
#: ``daqp_default_settings``, which are ``daqp.solve``'s defaults there); with another, DAQP is called from Python
DAQP_LAYOUT_VERSION = "0.11.0"


def _daqp_entry() -> Any:
    """DAQP's C ``daqp_quadprog`` and ``daqp_default_settings`` linked by name from the extension Python loaded,
    or None (no numba, another daqp release, no such symbols)."""
    if not COMPILED:
        return None
    try:
        from importlib.metadata import version

        import daqp
        import llvmlite.binding as llvm
        from numba import types

        if version("daqp") != DAQP_LAYOUT_VERSION:
            return None
        llvm.load_library_permanently(daqp.__file__)  # the module Python loaded: the same code
        if not (llvm.address_of_symbol("daqp_quadprog") and llvm.address_of_symbol("daqp_default_settings")):
            return None
        # pointers as integers of their width (the C ABI passes both alike)
        return (types.ExternalFunction("daqp_quadprog", types.void(types.uintp, types.uintp, types.uintp)),
                types.ExternalFunction("daqp_default_settings", types.void(types.uintp)))
    except (ImportError, OSError, RuntimeError):  # pragma: no cover - a numba or daqp build without them
        return None


_DAQP = _daqp_entry()
#: whether :func:`step` can call DAQP itself (else :func:`prepare`, ``daqp.solve`` and :func:`finish`)
DAQP_IN_KERNEL = _DAQP is not None
if DAQP_IN_KERNEL:
    _daqp_quadprog, _daqp_default_settings = _DAQP

# ------------------------------------------------------------------ the float buffer's fixed head
F_PREV_POS, F_PREV_ROT, F_HAS_PREV = 0, 3, 12  # the last wrist pose (the twist's start), 1.0 once there is one
F_ANGLE, F_OFFSET, F_TABLE = 13, 14, 15  # the estimator's angle and contact offset, the believed table (in)
F_PREV_FORCES, F_HAS_PREV_FORCES = 16, 28  # the controller's last forces (12), 1.0 when it has them
F_POS, F_ROT = 29, 32  # this step's (believed) wrist position and rotation
F_GOAL, F_THRESHOLD, F_OBJECTIVE = 41, 42, 43  # eq. 1's goal, eq. 10's threshold, the control solve's objective
F_LIMIT, F_MAX_ANGLE, F_OFFSET_WEIGHT, F_MAX_RATE = 44, 45, 46, 47  # the estimator's constants
F_WEIGHT, F_MAX_STEP, F_LATE_ANGLE, F_LATE_FORCE, F_NORMAL_FORCE, F_FRICTION = 48, 49, 50, 51, 52, 53
F_TARE, F_READING, F_SCALE = 54, 60, 66  # the F/T tare (6), this step's reading less it (6), the action scale (6)
F_Q_DLAM, F_TRUST, F_DEFAULT_PREVIOUS, F_ZEROS = 72, 84, 90, 102  # eq. 16's diagonal, the trust bound, ...
F_STIFFNESS_SCALE = 105  # the cup's learnt stiffness over the model's (TiltController.stiffness_scale; 1: none)
F_STEP = 114  # the estimation step's buffer (condensed.STEP_SIZE)
F_FINAL = F_STEP + condensed.STEP_SIZE  # the state at the new estimate and its wrench (STATE_SIZE + 6)
F_XM = F_FINAL + sk.STATE_SIZE + 6  # the measured displacement (6)
F_XLIN = F_XM + 6  # where the model is linearised (6)
F_SLOPE = F_XLIN + 6  # the model's stiffness there (36)
F_LG = F_SLOPE + 36  # L, G, the Hessian (3 x 36)
F_GEOMETRY = F_LG + 108  # the task's geometry (GEOMETRY_SIZE)
#: a whole step's results, copied out in one piece: x = (v, lambda, slacks) (26: the slacks' two 0 without soft
#: cones), the state at the new estimate and its wrench (STATE_SIZE + 6), the measured displacement (6), eq. 1's
#: goal, eq. 10's threshold, the new angle and contact offset
F_OUT = F_GEOMETRY + sk.GEOMETRY_SIZE
OUT_X, OUT_FINAL = 0, 26
OUT_XM = OUT_FINAL + sk.STATE_SIZE + 6
OUT_GOAL, OUT_THRESHOLD, OUT_ANGLE, OUT_OFFSET = OUT_XM + 6, OUT_XM + 7, OUT_XM + 8, OUT_XM + 9
OUT_SIZE = OUT_XM + 10
F_HEAD = F_OUT + OUT_SIZE  # the packed arrays start here

# ------------------------------------------------------------------ the integer buffer's fixed head
#: per query side (forward: the stiffness, inverse: the displacement): k + 1, the rows of the points, the columns
#: of their transpose, the tree's nodes; the float offsets of inv_scale, edge, points, points_t, boxes, the
#: side's two data arrays (counts and the stiffness field; moment rows and the ridge), its scratch q and weights
#: (and the inverse's moments, beta, prediction); the integer offsets of index, nodes, the scratch idx.
SIDE_K1, SIDE_N, SIDE_NT, SIDE_NN, SIDE_INV_SCALE, SIDE_EDGE, SIDE_POINTS, SIDE_POINTS_T, SIDE_BOXES, SIDE_DATA1, \
    SIDE_DATA2, SIDE_Q, SIDE_WEIGHTS, SIDE_MOMENTS, SIDE_BETA, SIDE_PREDICTION, SIDE_INDEX, SIDE_NODES, \
    SIDE_IDX = range(19)
SIDE_SIZE = 19
I_FORWARD, I_INVERSE = 0, SIDE_SIZE
I_EST_AT = 2 * SIDE_SIZE  # the estimation QP's parameter offsets (9)
I_CTL_AT = I_EST_AT + len(sk.ESTIMATOR_PARAMETERS)  # the control QP's (15, -1: absent)
I_CONST, I_CONST_SIZE = I_CTL_AT + len(sk.CONTROLLER_PARAMETERS), I_CTL_AT + len(sk.CONTROLLER_PARAMETERS) + 1
I_ROWS, I_NX, I_NZ, I_MS = I_CONST_SIZE + 1, I_CONST_SIZE + 2, I_CONST_SIZE + 3, I_CONST_SIZE + 4
#: DAQP's data's addresses (H, f, A, upper, lower: the condensed QP's work vector; its sense, int32), the float
#: offsets of its solution x and multipliers, DAQP's last exit flag and iterations
I_H, I_F, I_A, I_UPPER, I_LOWER, I_SENSE, I_X, I_LAM, I_FLAG, I_ITERATIONS = range(I_MS + 1, I_MS + 11)
#: DAQPProblem (80 bytes), DAQPSettings (136 bytes in 0.11.0; room for 256), DAQPResult (64 bytes), as int64 words
I_PROBLEM, I_SETTINGS, I_RESULT = I_ITERATIONS + 1, I_ITERATIONS + 11, I_ITERATIONS + 43
I_HEAD = I_RESULT + 8


class WholeStepBuffers:
    """The float and integer buffers :func:`prepare` and :func:`finish` run on, for one cup model and QP pair.

    Args:
        geometry: the task's geometry vector (:func:`agents.qp.step_kernels.geometry_vector`).
        stiffness_args, inverse_args: the cup model's compiled query arguments
            (:meth:`agents.qp.cup_model.LocallyLinearCupModel.query_arguments`); copied, with scratch of their own.
        est_at, ctl_at: the two QPs' parameter offsets (:data:`agents.qp.step_kernels.ESTIMATOR_PARAMETERS`, ...).
        control: the controller's :class:`agents.qp.condensed.CondensedControl` (its constants and sizes).
    """

    def __init__(self, geometry: Array, stiffness_args: tuple[Any, ...], inverse_args: tuple[Any, ...],
                 est_at: IntArray, ctl_at: IntArray, control: condensed.CondensedControl) -> None:
        floats: list[Array] = []
        ints: list[IntArray] = []
        self._float_size, self._int_size = F_HEAD, I_HEAD
        head = np.zeros(I_HEAD, dtype=np.int64)

        def put_float(values: Any) -> int:
            array = np.ascontiguousarray(values, dtype=np.float64).ravel()
            start = self._float_size
            floats.append(array)
            self._float_size += array.size
            return start

        def put_int(values: Any) -> int:
            array = np.ascontiguousarray(values, dtype=np.int64).ravel()
            start = self._int_size
            ints.append(array)
            self._int_size += array.size
            return start

        def side(base: int, args: tuple[Any, ...], data: tuple[Array, Array], inverse: bool) -> None:
            inv_scale, k1, edge, points, points_t, index, nodes, boxes = args[:8]
            head[base + SIDE_K1] = int(k1)
            head[base + SIDE_N] = points.shape[0]
            head[base + SIDE_NT] = points_t.shape[1]
            head[base + SIDE_NN] = nodes.shape[0]
            head[base + SIDE_INV_SCALE] = put_float(inv_scale)
            head[base + SIDE_EDGE] = put_float([edge])
            head[base + SIDE_POINTS] = put_float(points)
            head[base + SIDE_POINTS_T] = put_float(points_t)
            head[base + SIDE_BOXES] = put_float(boxes)
            head[base + SIDE_DATA1] = put_float(data[0])
            head[base + SIDE_DATA2] = put_float(data[1])
            head[base + SIDE_Q] = put_float(np.zeros(6))
            head[base + SIDE_WEIGHTS] = put_float(np.zeros(int(k1)))
            if inverse:
                head[base + SIDE_MOMENTS] = put_float(np.zeros(91))
                head[base + SIDE_BETA] = put_float(np.zeros(42))
                head[base + SIDE_PREDICTION] = put_float(np.zeros(6))
            head[base + SIDE_INDEX] = put_int(index)
            head[base + SIDE_NODES] = put_int(nodes)
            head[base + SIDE_IDX] = put_int(np.zeros(int(k1)))

        side(I_FORWARD, stiffness_args, (stiffness_args[8], stiffness_args[9]), False)
        side(I_INVERSE, inverse_args, (inverse_args[8], inverse_args[9]), True)
        head[I_EST_AT:I_EST_AT + est_at.size] = est_at
        head[I_CTL_AT:I_CTL_AT + ctl_at.size] = ctl_at
        head[I_CONST] = put_float(control.const)
        head[I_CONST_SIZE] = control.const.size
        head[I_ROWS] = control.rows
        head[I_NX], head[I_NZ], head[I_MS] = 24 + control.n_slack, 7 + control.n_slack, 6 + control.n_slack
        self.daqp_data = (control.H, control.f, control.A, control.upper, control.lower, control.sense)
        for slot, array in zip((I_H, I_F, I_A, I_UPPER, I_LOWER, I_SENSE), self.daqp_data, strict=True):
            assert array.flags.c_contiguous
            head[slot] = array.ctypes.data  # kept alive by self.daqp_data
        nz, m = control.H.shape[0], control.upper.size
        head[I_X] = put_float(np.zeros(nz))
        head[I_LAM] = put_float(np.zeros(m))
        self.floats = np.zeros(self._float_size)
        self.floats[F_GEOMETRY:F_GEOMETRY + sk.GEOMETRY_SIZE] = geometry
        start = F_HEAD
        for array in floats:
            self.floats[start:start + array.size] = array
            start += array.size
        self.ints = np.zeros(self._int_size, dtype=np.int64)
        self.ints[:I_HEAD] = head
        start = I_HEAD
        for array in ints:
            self.ints[start:start + array.size] = array
            start += array.size
        self.work = control.work

    def solution(self) -> Array:
        """A view of DAQP's solution z of the condensed control QP, as :func:`step` left it."""
        return self.floats[self.ints[I_X]:self.ints[I_X] + self.daqp_data[0].shape[0]]


# ------------------------------------------------------------------ the kernels
@_njit(cache=True, nogil=True)
def _side_arrays(floats: Array, ints: IntArray, base: int) -> tuple[Any, ...]:
    """One query side's arrays as views of the buffers (see the integer buffer's head)."""
    k1, n, nt, nn = ints[base + SIDE_K1], ints[base + SIDE_N], ints[base + SIDE_NT], ints[base + SIDE_NN]
    inv_scale = floats[ints[base + SIDE_INV_SCALE]:ints[base + SIDE_INV_SCALE] + 6]
    edge = floats[ints[base + SIDE_EDGE]]
    points = floats[ints[base + SIDE_POINTS]:ints[base + SIDE_POINTS] + 6 * n].reshape(n, 6)
    points_t = floats[ints[base + SIDE_POINTS_T]:ints[base + SIDE_POINTS_T] + 6 * nt].reshape(6, nt)
    boxes = floats[ints[base + SIDE_BOXES]:ints[base + SIDE_BOXES] + 12 * nn].reshape(nn, 12)
    index = ints[ints[base + SIDE_INDEX]:ints[base + SIDE_INDEX] + n]
    nodes = ints[ints[base + SIDE_NODES]:ints[base + SIDE_NODES] + 4 * nn].reshape(nn, 4)
    q = floats[ints[base + SIDE_Q]:ints[base + SIDE_Q] + 6]
    weights = floats[ints[base + SIDE_WEIGHTS]:ints[base + SIDE_WEIGHTS] + k1]
    idx = ints[ints[base + SIDE_IDX]:ints[base + SIDE_IDX] + k1]
    return k1, inv_scale, edge, points, points_t, index, nodes, boxes, q, weights, idx


@_njit(cache=True, nogil=True)
def prepare(obs: Array, floats: Array, ints: IntArray, est_vec: Array, ctl_vec: Array, work: Array) -> int:
    """The step from the observation to the condensed control QP's DAQP data (see the module docstring).

    ``obs``: the observation (float64); ``floats``, ``ints``: :class:`WholeStepBuffers`' buffers, the
    estimator's and controller's state written in; ``est_vec``, ``ctl_vec``: the two QPs' parameter vectors;
    ``work``: the condensed control QP's work vector. Returns :data:`READY` or why the per-call step must take
    this step; nothing of the estimator's, the controller's or the wrist's state is changed either way (the
    new angle and offset are in the estimation step's scalars, the wrist in ``F_POS``/``F_ROT``).
    """
    geometry = floats[F_GEOMETRY:F_GEOMETRY + sk.GEOMETRY_SIZE]
    position = floats[F_POS:F_POS + 3]
    rotation = floats[F_ROT:F_ROT + 9].reshape(3, 3)
    for i in range(3):
        position[i] = obs[i]
    position[2] = position[2] - floats[F_TABLE] if floats[F_TABLE] != 0.0 else position[2]
    sk.quat_to_matrix(obs[3:7], rotation)
    reading = floats[F_READING:F_READING + 6]
    for i in range(6):
        reading[i] = obs[7 + i] - floats[F_TARE + i]
    buf = floats[F_STEP:F_STEP + condensed.STEP_SIZE]
    state = buf[condensed.STEP_STATE:condensed.STEP_W]
    W = buf[condensed.STEP_W:condensed.STEP_VR]
    v_r = buf[condensed.STEP_VR:condensed.STEP_QV]
    if floats[F_HAS_PREV] != 0.0:
        sk.wrist_twist(floats[F_PREV_POS:F_PREV_POS + 3], floats[F_PREV_ROT:F_PREV_ROT + 9].reshape(3, 3), position,
                       rotation, v_r)
    else:
        sk.wrist_twist(position, rotation, position, rotation, v_r)
    angle, offset = floats[F_ANGLE], floats[F_OFFSET]
    sk.observe(geometry, angle, offset, position, rotation, reading, state, W)
    x_lin = floats[F_XLIN:F_XLIN + 6]
    for i in range(6):
        x_lin[i] = state[sk.X_AT + i]
    slope = floats[F_SLOPE:F_SLOPE + 36].reshape(6, 6)
    k1, inv_scale, edge, points, points_t, index, nodes, boxes, q, weights, idx = _side_arrays(floats, ints, I_FORWARD)
    n = ints[I_FORWARD + SIDE_N]
    counts = floats[ints[I_FORWARD + SIDE_DATA1]:ints[I_FORWARD + SIDE_DATA1] + n]
    field = floats[ints[I_FORWARD + SIDE_DATA2]:ints[I_FORWARD + SIDE_DATA2] + 36 * n].reshape(n, 36)
    if not cup_kernels.stiffness_query(x_lin, inv_scale, k1, edge, points, points_t, index, nodes, boxes, counts,
                                       field, q, weights, idx, slope):
        return STIFFNESS_FAILED
    LG = floats[F_LG:F_LG + 108].reshape(3, 6, 6)
    sk.linearise(slope, x_lin, LENGTH, EIG_FLOOR, LG[0], LG[1], LG[2])
    k1, inv_scale, edge, points, points_t, index, nodes, boxes, q, weights, idx = _side_arrays(floats, ints, I_INVERSE)
    b = I_INVERSE
    n = ints[b + SIDE_N]
    moment_rows = floats[ints[b + SIDE_DATA1]:ints[b + SIDE_DATA1] + 91 * n].reshape(n, 91)
    reg = floats[ints[b + SIDE_DATA2]:ints[b + SIDE_DATA2] + 91].reshape(7, 13)
    moments = floats[ints[b + SIDE_MOMENTS]:ints[b + SIDE_MOMENTS] + 91].reshape(7, 13)
    beta = floats[ints[b + SIDE_BETA]:ints[b + SIDE_BETA] + 42].reshape(7, 6)
    prediction = floats[ints[b + SIDE_PREDICTION]:ints[b + SIDE_PREDICTION] + 6]
    if not cup_kernels.affine_query(W, inv_scale, k1, edge, points, points_t, index, nodes, boxes, moment_rows, reg,
                                    q, weights, idx, moments, beta, prediction):
        return DISPLACEMENT_FAILED
    X_m = floats[F_XM:F_XM + 6]
    for i in range(6):
        X_m[i] = prediction[i]
    scalars = buf[condensed.STEP_SCALARS:condensed.STEP_X]
    scalars[0], scalars[1], scalars[2] = angle, offset, floats[F_LIMIT]
    scalars[3], scalars[4], scalars[5] = floats[F_MAX_ANGLE], floats[F_OFFSET_WEIGHT], floats[F_MAX_RATE]
    final = floats[F_FINAL:F_FINAL + sk.STATE_SIZE + 6]
    est_at = ints[I_EST_AT:I_EST_AT + len(sk.ESTIMATOR_PARAMETERS)]
    if not condensed.estimation_step(geometry, buf, X_m, LG, est_vec, est_at, position, rotation, reading, final):
        return ESTIMATION_DEGENERATE
    angle = scalars[0]
    # the plan (FusedCupStep.plan): eq. 1's goal, eq. 10's threshold, the control QP's parameters
    max_step = floats[F_MAX_STEP]
    goal = min(max(obs[13] - angle, -max_step), max_step)
    threshold = floats[F_LATE_FORCE] if angle >= floats[F_LATE_ANGLE] else floats[F_NORMAL_FORCE]
    floats[F_GOAL], floats[F_THRESHOLD] = goal, threshold
    previous = floats[F_PREV_FORCES:F_PREV_FORCES + 12] if floats[F_HAS_PREV_FORCES] != 0.0 else \
        floats[F_DEFAULT_PREVIOUS:F_DEFAULT_PREVIOUS + 12]
    ctl_at = ints[I_CTL_AT:I_CTL_AT + len(sk.CONTROLLER_PARAMETERS)]
    sk.controller_parameters(final[:sk.STATE_SIZE], final[sk.STATE_SIZE:], LG[0], slope, floats[F_WEIGHT], goal,
                             previous, floats[F_Q_DLAM:F_Q_DLAM + 12], floats[F_TRUST:F_TRUST + 6],
                             floats[F_ZEROS:F_ZEROS + 3], threshold, floats[F_FRICTION], ctl_vec, ctl_at)
    scale = floats[F_STIFFNESS_SCALE]
    if scale != 1.0:  # eq. 14's slope times the learnt stiffness, as FusedCupStep.plan scales it
        for i in range(ctl_at[3], ctl_at[3] + 72):
            ctl_vec[i] *= scale
    const = floats[ints[I_CONST]:ints[I_CONST] + ints[I_CONST_SIZE]]
    if not condensed.control_condense(ctl_vec, ctl_at, const, work, ints[I_ROWS]):
        return CONTROL_DEGENERATE
    return READY


@_njit(cache=True, nogil=True)
def finish(z: Array, floats: Array, ints: IntArray, work: Array, action: Array) -> bool:
    """After DAQP's solve z of the condensed control QP: x = (v, lambda, slacks) into the condensed QP's x, its
    objective into ``F_OBJECTIVE``, the unit action (float32) into ``action``, this step's wrist and forces kept
    for the next step and the step's results into ``F_OUT``. False, nothing kept, when the objective is not
    finite (the per-call step takes the step from its plan).
    """
    x0, Z, _, _, _, _, _, P, q, x = condensed.work_views(work, ints[I_NX], ints[I_NZ], ints[I_ROWS], ints[I_MS])
    objective = condensed.control_expand(z, x0, Z, P, q, x)
    floats[F_OBJECTIVE] = objective
    if not math.isfinite(objective):
        return False
    sk.unit_action(x[:12], floats[F_SCALE:F_SCALE + 6], action)
    for i in range(12):
        floats[F_PREV_POS + i] = floats[F_POS + i]
        floats[F_PREV_FORCES + i] = x[12 + i]
    floats[F_HAS_PREV] = 1.0
    floats[F_HAS_PREV_FORCES] = 1.0
    out = floats[F_OUT:F_OUT + OUT_SIZE]
    out[:] = 0.0
    for i in range(x.size):
        out[OUT_X + i] = x[i]
    for i in range(sk.STATE_SIZE + 6):
        out[OUT_FINAL + i] = floats[F_FINAL + i]
    for i in range(6):
        out[OUT_XM + i] = floats[F_XM + i]
    out[OUT_GOAL], out[OUT_THRESHOLD] = floats[F_GOAL], floats[F_THRESHOLD]
    out[OUT_ANGLE] = floats[F_STEP + condensed.STEP_SCALARS]
    out[OUT_OFFSET] = floats[F_STEP + condensed.STEP_SCALARS + 1]
    return True


@_njit(cache=True, nogil=True)
def solve_daqp(floats: Array, ints: IntArray) -> int:
    """DAQP's ``daqp_quadprog`` on the condensed control QP (the data :func:`prepare` wrote), as ``daqp.solve``
    calls it: the default settings, no break points, x and the multipliers zeroed first. Returns its exit flag;
    the solution into the float buffer (:meth:`WholeStepBuffers.solution`)."""
    nz = ints[I_NZ]
    m = ints[I_MS] + ints[I_ROWS]
    x = floats[ints[I_X]:ints[I_X] + nz]
    lam = floats[ints[I_LAM]:ints[I_LAM] + m]
    x[:] = 0.0
    lam[:] = 0.0
    words = ints[I_PROBLEM:I_RESULT + 8]
    words[:] = 0
    halves = words.view(np.int32)
    halves[0], halves[1], halves[2] = nz, m, ints[I_MS]  # n, m, ms (the simple bounds first)
    words[2], words[3], words[4] = ints[I_H], ints[I_F], ints[I_A]
    words[5], words[6], words[7] = ints[I_UPPER], ints[I_LOWER], ints[I_SENSE]  # then break_points NULL, nh 0, type 0
    base = ints.ctypes.data
    problem = base + 8 * I_PROBLEM
    settings = base + 8 * I_SETTINGS
    result = base + 8 * I_RESULT
    _daqp_default_settings(settings)
    words[I_RESULT - I_PROBLEM] = x.ctypes.data
    words[I_RESULT - I_PROBLEM + 1] = lam.ctypes.data
    _daqp_quadprog(result, problem, settings)
    flag = halves[2 * (I_RESULT - I_PROBLEM) + 8]  # DAQPResult.exitflag, at byte 32
    ints[I_FLAG] = flag
    ints[I_ITERATIONS] = halves[2 * (I_RESULT - I_PROBLEM) + 9]  # DAQPResult.iter, at byte 36
    return flag


@_njit(cache=True, nogil=True)
def step(obs: Array, floats: Array, ints: IntArray, est_vec: Array, ctl_vec: Array, work: Array,
         action: Array) -> int:
    """:func:`prepare`, DAQP (:func:`solve_daqp`) and :func:`finish` in one call: :data:`READY` when the step is
    done (the action written), else why not (:data:`NOT_SOLVED`: DAQP's flag not 1 or 2, e.g. infeasible)."""
    code = prepare(obs, floats, ints, est_vec, ctl_vec, work)
    if code != READY:
        return code
    flag = solve_daqp(floats, ints)
    if flag != 1 and flag != 2:
        return NOT_SOLVED
    z = floats[ints[I_X]:ints[I_X] + ints[I_NZ]]
    if not finish(z, floats, ints, work, action):
        return NOT_FINITE
    return READY


# the kernels above inline the cup model's, the step's and the condensed QPs' kernels and constants
jit.guard_cache(__name__, cup_kernels, sk, condensed, local_model, jit)
