"""A control step's physics and truth in two compiled calls: MuJoCo's C API from numba kernels.

:class:`~suction_gym.sim.scene.Scene` with ``stepping="compiled"`` (the default where numba is
installed) runs the environment's step in two calls instead of a few hundred Python operations:

* :func:`step_action` checks, clips and scales the action, turns it into the world frame,
  and steps the period: it writes each wrist set-point into the mocap body, calls ``mj_step``
  of MuJoCo's shared library chunk by chunk (no Python between the physics steps) and checks
  the seal at its steps, breaking it there, exactly as the chunk-by-chunk Python loop
  (``stepping="python"``) does;
* :func:`observe_and_truth` reads the observation's wrist pose and F/T reading and the step's
  truth (tilt, pivot-edge points, contact wrench, seal margin, cup bend, the table's forces on
  the edge) from the data;
* :func:`approach` runs the start's approach (``Scene.approach``'s loop) at a reset.

Bitwise the Python path's values: the set-points' quaternions come from MuJoCo's own
``mju_axisAngle2Quat`` and ``mju_mulQuat``; every matrix product numpy computed with BLAS is
``np.dot`` here, which numba hands to the same BLAS kernels; the rest are the same IEEE
operations in the same order. Two exceptions, a few ULPs apart (``tests/test_env_reference.py``
names them): the cup's bend (libm's ``hypot``, not CPython's), and the seal check within a
period, which sums its rows in order (equal to rounding, as the rollout's batched check).

MuJoCo's functions are linked by name from the library the bindings loaded (so the kernels
can be cached on disk); they take the model and data structs' addresses, which the bindings
expose as ``_address`` (:func:`struct_address`).
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np

try:
    import llvmlite.binding as llvm
    from numba import njit, types
    from numba.core.errors import NumbaPerformanceWarning as PERFORMANCE_WARNING

    def _library_path() -> str:
        folder = Path(mujoco.__file__).parent
        candidates = sorted(folder.glob("libmujoco.so*")) + sorted(folder.glob("libmujoco*.dylib"))
        if not candidates:
            raise ImportError(f"MuJoCo's shared library is not beside its bindings ({folder})")
        return str(candidates[0])

    llvm.load_library_permanently(_library_path())  # the same file the bindings loaded: the same symbols
    # pointers as integers of their width (the C ABI passes both alike)
    _mj_step = types.ExternalFunction("mj_step", types.void(types.uintp, types.uintp))
    _mju_axisAngle2Quat = types.ExternalFunction("mju_axisAngle2Quat",
                                                 types.void(types.uintp, types.uintp, types.float64))
    _mju_mulQuat = types.ExternalFunction("mju_mulQuat", types.void(types.uintp, types.uintp, types.uintp))
    AVAILABLE = True
except (ImportError, OSError, RuntimeError):  # pragma: no cover - no numba, or a MuJoCo build without its library
    AVAILABLE = False
    PERFORMANCE_WARNING = Warning

    def njit(*args, **kwargs):  # type: ignore[no-redef]
        """Stand-in for ``numba.njit``: the kernels stay plain Python, unused (the scene steps otherwise)."""
        if args and callable(args[0]):
            return args[0]
        return lambda function: function

#: ``observe_and_truth``'s ``truth`` layout
TRUTH_SIZE = 20
TILT, OFF_AXIS, WRENCH, SEAL_MARGIN, BEND, NORMAL_FORCES, EDGE, LIFT, SEALED = 0, 1, 2, 8, 9, 10, 12, 18, 19


def struct_address(struct: mujoco.MjModel | mujoco.MjData) -> int:
    """The C address of a MuJoCo model or data struct (the bindings' ``_address``, their interop handle)."""
    return int(struct._address)


@njit(cache=True)
def cup_bend(ax: float, ay: float, az: float) -> float:
    """The lip's bend, rad: the x, y norm of the rotation vector of rigid_end_from_lip = Rx(ax) Ry(ay) Rz(az).

    X's rotation is its inverse, whose rotation vector has the same x, y norm; taken from the
    antisymmetric part of the matrix, in scalars (the Python stepping calls this too).
    """
    ca, sa, cb, sb, cc, sc = math.cos(ax), math.sin(ax), math.cos(ay), math.sin(ay), math.cos(az), math.sin(az)
    m00, m11, m22 = cb * cc, -sa * sb * sc + ca * cc, ca * cb
    m02, m20 = sb, -ca * sb * cc + sa * sc
    m12, m21 = -sa * cb, ca * sb * sc + sa * cc
    angle = math.acos(max(-1.0, min(1.0, 0.5 * (m00 + m11 + m22 - 1.0))))
    scale = 0.5 if angle < 1e-6 else angle / (2.0 * math.sin(angle))
    return scale * math.hypot(m21 - m12, m02 - m20)


@njit(cache=True)
def _seal_exceeded(A: np.ndarray, A_weight: np.ndarray, b: np.ndarray, contact: np.ndarray,
                   world_z: np.ndarray) -> bool:  # pragma: no cover - compiled
    for i in range(b.shape[0]):
        s = 0.0
        for j in range(6):
            s += A[i, j] * contact[j]
        w = 0.0
        for j in range(3):
            w += A_weight[i, j] * world_z[j]
        if s + w > b[i]:
            return True
    return False


@njit(cache=True)
def step_period(model: int, data: int, mocap_pos: np.ndarray, mocap_quat: np.ndarray, delta_position: np.ndarray,
                axis: np.ndarray, angle: float, fractions: np.ndarray, segments: np.ndarray, seal: int,
                eq_active: np.ndarray, contact: np.ndarray, world_z: np.ndarray, A: np.ndarray, A_weight: np.ndarray,
                b: np.ndarray) -> bool:  # pragma: no cover - compiled
    """Step one period's ``segments`` (rows: set-point index or -1 to hold, physics steps, check the seal after).

    Set-point ``k``: the wrist at ``start + fractions[k] * delta_position``, turned by
    ``fractions[k] * angle`` about ``axis`` from its start orientation. The seal (equality
    ``seal``; ``seal < 0``: no seal) breaks at the first check where ``A contact + A_weight
    world_z > b`` in a row. Returns True when it broke in this period.
    """
    start_pos = mocap_pos.copy()
    start_quat = mocap_quat.copy()
    quat_step = np.zeros(4)
    broke = False
    for row in range(segments.shape[0]):
        k = segments[row, 0]
        if k >= 0:
            fraction = fractions[k]
            for i in range(3):
                mocap_pos[i] = start_pos[i] + fraction * delta_position[i]
            _mju_axisAngle2Quat(quat_step.ctypes.data, axis.ctypes.data, fraction * angle)
            _mju_mulQuat(mocap_quat.ctypes.data, quat_step.ctypes.data, start_quat.ctypes.data)
        for _ in range(segments[row, 1]):
            _mj_step(model, data)
        if segments[row, 2] and seal >= 0 and eq_active[seal]:
            if _seal_exceeded(A, A_weight, b, contact, world_z):
                eq_active[seal] = 0
                broke = True
    return broke


def step_constants(scale: np.ndarray, world_from_task: np.ndarray, fractions: np.ndarray, A: np.ndarray,
                   A_weight: np.ndarray, b: np.ndarray, model: int, data: int, seal: int,
                   segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`step_action`'s constants and integers, each in one array (fewer arguments: a cheaper call)."""
    constants = np.concatenate([scale, np.ravel(world_from_task), fractions, np.ravel(A), np.ravel(A_weight), b])
    integers = np.concatenate([[model, data, seal, len(fractions), len(b), len(segments)],
                               np.ravel(segments)]).astype(np.int64)
    return constants, integers


@njit(cache=True)
def step_action(action: np.ndarray, constants: np.ndarray, integers: np.ndarray, mocap_pos: np.ndarray,
                mocap_quat: np.ndarray, eq_active: np.ndarray, contact: np.ndarray,
                world_z: np.ndarray) -> int:  # pragma: no cover - compiled
    """The environment's step of ``action`` (6, task frame, unit-scaled): -1 if not finite (nothing moved), else
    1 when the seal broke in the period, 0 otherwise.

    As ``BlockTiltEnv.step`` and :meth:`Scene.move_wrist <suction_gym.sim.scene.Scene.move_wrist>`
    compute it: clipped to [-1, 1], times the action scale, into the world by
    ``world_from_task``, the rotation's angle from its dot product, then :func:`step_period`.
    ``constants`` and ``integers`` from :func:`step_constants`.
    """
    for i in range(6):
        if not math.isfinite(action[i]):
            return -1
    model, data, seal = integers[0], integers[1], integers[2]
    n_fractions, n_rows, n_segments = integers[3], integers[4], integers[5]
    segments = integers[6:6 + 3 * n_segments].reshape(n_segments, 3)
    scale = constants[0:6]
    world_from_task = constants[6:15].reshape(3, 3)
    fractions = constants[15:15 + n_fractions]
    at = 15 + n_fractions
    A = constants[at:at + 6 * n_rows].reshape(n_rows, 6)
    A_weight = constants[at + 6 * n_rows:at + 9 * n_rows].reshape(n_rows, 3)
    b = constants[at + 9 * n_rows:at + 10 * n_rows]
    twist = np.empty(6)
    for i in range(6):
        twist[i] = min(max(action[i], -1.0), 1.0) * scale[i]
    delta_position = np.dot(world_from_task, twist[:3])
    delta_rotvec = np.dot(world_from_task, twist[3:])
    angle = math.sqrt(np.dot(delta_rotvec, delta_rotvec))
    if angle > 0:
        axis = delta_rotvec / angle
    else:
        axis = np.array([1.0, 0.0, 0.0])
    broke = step_period(model, data, mocap_pos, mocap_quat, delta_position, axis, angle, fractions, segments, seal,
                        eq_active, contact, world_z, A, A_weight, b)
    return 1 if broke else 0


@njit(cache=True)
def approach(model: int, data: int, mocap_pos: np.ndarray, step: float, limit: float, preload: float, tare_z: float,
             ft: np.ndarray, mount_z: np.ndarray, weight_z: float, lip_xpos: np.ndarray, pad_xpos: np.ndarray,
             pad_xmat: np.ndarray, seal: int, eq_active: np.ndarray, contact: np.ndarray, world_z: np.ndarray,
             A: np.ndarray, A_weight: np.ndarray, b: np.ndarray) -> tuple[bool, float, bool]:  # pragma: no cover
    """The start's approach for the cup, as ``Scene.approach``'s loop: (preload reached, push N, seal broke).

    Every physics step: the wrist ``step`` m down, ``mj_step``, the vacuum seals once the lip
    reaches the pad's top (``contact_gap() <= 0``), the seal check, the tared push ``tare_z -
    Fz``; stops at ``preload`` or past ``limit`` m of travel (not reached).
    """
    travel, push = 0.0, 0.0
    broke = False
    normal = pad_xmat.reshape(3, 3)[:, 2]
    while True:
        mocap_pos[2] -= step
        travel += step
        _mj_step(model, data)
        if not eq_active[seal] and np.dot(lip_xpos - pad_xpos, normal) <= 0.0:
            eq_active[seal] = 1
        if eq_active[seal] and _seal_exceeded(A, A_weight, b, contact, world_z):
            eq_active[seal] = 0
            broke = True
        push = tare_z - (-ft[2] - mount_z[2] * weight_z)
        if push >= preload:
            return True, push, broke
        if travel > limit:
            return False, push, broke


#: the layout of ``observe_and_truth``'s ``constants`` (:func:`truth_constants`) and ``indices``
_W, _Q, _E, _LIP, SENSOR, _A = 0, 9, 13, 19, 20, 34
MOCAP, FT_ADR, MOUNT, BLOCK, CONTACT_ADR, EFFECTOR, HINGE_ADR, SEAL, BLOCK_GEOM, TABLE_GEOM = range(10)


def truth_constants(world_from_task: np.ndarray, frame_quat_inverse: np.ndarray, edge_object: np.ndarray,
                    lip_weight: float, sensor: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``observe_and_truth``'s constants in one array (``sensor``: weight along z, com z, bias (6), noise std (6))."""
    return np.concatenate([np.ravel(world_from_task), frame_quat_inverse, np.ravel(edge_object), [lip_weight],
                           sensor, np.ravel(A), b])


@njit(cache=True)
def observe_and_truth(obs: np.ndarray, truth: np.ndarray, noise: np.ndarray, reference: float, phase: float,
                      table_height: float, constants: np.ndarray, indices: np.ndarray, xpos: np.ndarray,
                      xmat: np.ndarray, sensordata: np.ndarray, qpos: np.ndarray, mocap_pos: np.ndarray,
                      mocap_quat: np.ndarray, eq_active: np.ndarray, geom: np.ndarray, position: np.ndarray,
                      efc_address: np.ndarray, efc_force: np.ndarray) -> None:  # pragma: no cover - compiled
    """The observation (15) and the step's truth (``TRUTH_SIZE``) from the data, the cup's scene.

    ``obs``: the wrist's task-frame position and orientation (tool-down hemisphere), one F/T
    reading (``noise``: its standard normal draws), ``reference`` and ``phase``: as
    ``Scene.wrist_pose_task`` and ``ForceTorqueSensor.read``. ``truth``: ``[tilt, off-axis
    angle, contact wrench (6), seal margin, cup bend, edge normal forces (2), edge points
    (2 x 3), edge lift, sealed (1 or 0)]``, as ``Scene.tilt``, ``edge_points_world``,
    ``edge_lift``, the cup's ``contact_wrench``, ``seal_margin`` and ``bend`` and
    ``Scene.edge_normal_forces``. ``constants`` from :func:`truth_constants`; ``indices``
    name the bodies, sensor addresses, the seal and the geoms (``MOCAP`` ... ``TABLE_GEOM``);
    the rest are the data's arrays and its contacts' fields.
    """
    n_rows = (constants.shape[0] - _A) // 7
    world_from_task = constants[_W:_W + 9].reshape(3, 3)
    frame_quat_inverse = constants[_Q:_Q + 4]
    edge_object = constants[_E:_E + 6].reshape(2, 3)
    lip_weight = constants[_LIP]
    sensor = constants[SENSOR:SENSOR + 14]
    A = constants[_A:_A + 6 * n_rows].reshape(n_rows, 6)
    b = constants[_A + 6 * n_rows:]
    mocap = indices[MOCAP]
    mocap_pos, mocap_quat = mocap_pos[mocap], mocap_quat[mocap]
    ft = sensordata[indices[FT_ADR]:indices[FT_ADR] + 6]
    mount_z = xmat[indices[MOUNT], 6:9]
    block_xpos = xpos[indices[BLOCK]]
    block_xmat = xmat[indices[BLOCK]].reshape(3, 3)
    contact = sensordata[indices[CONTACT_ADR]:indices[CONTACT_ADR] + 6]
    world_z = xmat[indices[EFFECTOR], 6:9]
    hinges = qpos[indices[HINGE_ADR]:indices[HINGE_ADR] + 3]
    seal, block_geom, table_geom = indices[SEAL], indices[BLOCK_GEOM], indices[TABLE_GEOM]
    # the wrist in the task frame
    obs[0:3] = np.dot(world_from_task.T, mocap_pos)
    quat = obs[3:7]
    _mju_mulQuat(quat.ctypes.data, frame_quat_inverse.ctypes.data, mocap_quat.ctypes.data)
    if quat[1] < 0.0:
        for i in range(4):
            quat[i] = -quat[i]
    # the F/T reading: the cup's wrench on the robot, weight compensated, bias and noise
    weight_z, com_z = sensor[0], sensor[1]
    wrench = obs[7:13]
    for i in range(6):
        wrench[i] = -ft[i]
    wx, wy = mount_z[0] * weight_z, mount_z[1] * weight_z
    wrench[0] -= wx
    wrench[1] -= wy
    wrench[2] -= mount_z[2] * weight_z
    wrench[3] += com_z * wy
    wrench[4] -= com_z * wx
    for i in range(6):
        wrench[i] += sensor[2 + i]
    for i in range(6):
        wrench[i] += noise[i] * sensor[8 + i]
    obs[13] = reference
    obs[14] = phase
    # the block: tilt about the task's +y (world_from_task is a rotation about z by 0 or pi) and off the axis
    sign = world_from_task[0, 0]
    r00, r20, r11 = sign * block_xmat[0, 0], block_xmat[2, 0], sign * block_xmat[1, 1]
    truth[TILT] = math.atan2(-r20, r00)
    truth[OFF_AXIS] = math.acos(max(-1.0, min(1.0, r11)))
    edge = truth[EDGE:EDGE + 6].reshape(2, 3)
    edge[:, :] = block_xpos + np.dot(edge_object, block_xmat.T)
    truth[LIFT] = min(edge[0, 2], edge[1, 2]) - table_height
    # the cup: its wrench on the block at the contact, the seal's slack, the bend
    cup = truth[WRENCH:WRENCH + 6]
    for i in range(6):
        cup[i] = contact[i]
    for i in range(3):
        cup[i] += lip_weight * world_z[i]
    truth[SEALED] = 1.0 if eq_active[seal] else 0.0
    if eq_active[seal]:
        slack = b - np.dot(A, cup)
        truth[SEAL_MARGIN] = slack.min() / b[0]
    else:
        truth[SEAL_MARGIN] = -math.inf
    truth[BEND] = cup_bend(hinges[0], hinges[1], hinges[2])
    # the table's normal force on each end of the pivot edge: block-table contacts within 1 cm of an end
    truth[NORMAL_FORCES] = 0.0
    truth[NORMAL_FORCES + 1] = 0.0
    for c in range(geom.shape[0]):
        address = efc_address[c]
        g0, g1 = geom[c, 0], geom[c, 1]
        if address < 0 or not ((g0 == block_geom and g1 == table_geom) or (g0 == table_geom and g1 == block_geom)):
            continue
        best, best_distance = 0, math.inf
        for k in range(2):
            dx, dy, dz = position[c, 0] - edge[k, 0], position[c, 1] - edge[k, 1], position[c, 2] - edge[k, 2]
            distance = dx * dx + dy * dy + dz * dz
            if distance < best_distance:
                best, best_distance = k, distance
        if best_distance <= 1e-4:
            truth[NORMAL_FORCES + best] += efc_force[address]


def period_segments(motion_chunks: list[tuple[float, int]], frame_skip: int, check_every: int,
                    done: int = 0, hold_only: bool = False) -> np.ndarray:
    """The rows :func:`step_period` runs for a period (n x 3 int64), the Python loop's chunks and checks.

    Moving chunks (set-point index, steps, a check when the step count reaches the check
    grid), then the rest of the ``frame_skip`` steps with the wrist held, cut at the grid and
    checked after each piece. ``hold_only``: ``frame_skip`` held steps from ``done`` (``Scene.run``).
    """
    rows: list[tuple[int, int, int]] = []
    if not hold_only:
        for k, (_, chunk) in enumerate(motion_chunks):
            done += chunk
            rows.append((k, chunk, int(done % check_every == 0)))
    remaining = frame_skip - (0 if hold_only else done)
    while remaining > 0:
        chunk = min(remaining, check_every - done % check_every)
        remaining -= chunk
        done += chunk
        rows.append((-1, chunk, 1))
    return np.array(rows, dtype=np.int64).reshape(-1, 3)
