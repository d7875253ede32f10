"""Block-tilt geometry for the QP agent: poses, cup displacement and the QPs' Jacobians.

Everything is in the task frame of :class:`~suction_gym.tasks.Task` (z up, x towards
the pivot edge, tilt = rotation by theta about +y about the edge ``x = a/2`` on the
nominal table). The system's configuration is ``x = (x_o, x_r)``: the block's pose
(centre position, rotation) and the wrist's (tool frame) pose. Its generalized
velocity ``v = (v_o, w_o, v_r, w_r)`` (12) stacks the linear velocity of the block's
centre, the block's angular velocity, the wrist origin's linear velocity and the
wrist's angular velocity, all in the task frame, over one control step (Δt = 1, paper
eq. 3). The map Ω of eq. 3 is ``p <- p + v``, ``R <- exp([w]) R`` for both bodies,
which is exactly how the environment applies a wrist twist increment.

The cup displacement ``X = (p, r)`` is the pose of the cup's rigid end in the contact
frame (translation, rotation vector). Two Jacobians of it appear:

* ``J_X`` (6 x 12): ``ΔX = J_X v`` in X's own coordinates (translation rate and
  rotation-vector rate, through the inverse left Jacobian of SO(3)); the cup model's
  stiffness ``K = dW/dX`` is in these coordinates (eq. 2, 6, 14);
* ``J_xi`` (6 x 12): the rigid end's twist relative to the contact frame, measured at
  the lip centre, in the contact frame. It is the one conjugate to the contact wrench
  W (about the lip, contact frame): ``W . J_xi v`` is the work the cup's wrench does,
  the first-order change of the cup's elastic energy (eq. 6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from suction_gym.mechanics.rotations import left_jacobian_inverse, matrix_to_rotvec, rotation_y, rotvec_to_matrix, skew
from suction_gym.tasks import Task

Array = NDArray[np.float64]
_EYE3 = np.eye(3)


@dataclass(frozen=True)
class BlockState:
    """The system's geometry at one configuration (task frame unless stated)."""

    angle: float
    object_rotation: Array
    object_position: Array  # block centre (centre of mass)
    contact_rotation: Array
    contact_position: Array
    wrist_rotation: Array
    wrist_position: Array
    rigid_end_position: Array
    edge_points: Array  # (2, 3)
    X: Array  # cup displacement (rigid end in the contact frame)
    contact_offset: float = 0.0  # the lip's offset along the block's outward top normal, m


class BlockTiltKinematics:
    """Geometry of the nominal task (see the module docstring)."""

    def __init__(self, task: Task) -> None:
        self.task = task
        a, _, h = (float(v) for v in task.block_size)
        self.pivot = np.array([a / 2.0, 0.0, float(task.table_height)])
        self.centre_from_pivot = np.array([-a / 2.0, 0.0, h / 2.0])
        self.contact_point_object = np.asarray(task.contact_point_object, dtype=np.float64)
        self.contact_rotation_object = np.asarray(task.contact_rotation_object, dtype=np.float64)
        self.edge_points_object = np.asarray(task.edge_points_object, dtype=np.float64)
        self.tool_from_rigid_end = np.asarray(task.tool_from_rigid_end, dtype=np.float64)
        self.weight = float(task.block_mass * task.gravity)
        # outward normal of the face the cup is sealed on (object frame): against the contact z
        self.contact_normal_object = -self.contact_rotation_object[:, 2]

    # ------------------------------------------------------------------ poses
    def object_pose(self, angle: float) -> tuple[Array, Array]:
        """Block rotation and centre for a tilt ``angle`` about the pivot edge."""
        R = rotation_y(angle)
        return R, self.pivot + R @ self.centre_from_pivot

    def state(self, angle: float, wrist_position: ArrayLike, wrist_rotation: ArrayLike,
              contact_offset: float = 0.0) -> BlockState:
        """The geometry for a tilt angle, a wrist pose and the lip's offset along the face normal.

        ``contact_offset`` moves the contact frame along the face's outward normal: a pad
        glued on the block, or a table that is not where the task says it is, shows up
        as one.
        """
        R_o, p_o = self.object_pose(angle)
        R_c = R_o @ self.contact_rotation_object
        p_c = p_o + R_o @ (self.contact_point_object + contact_offset * self.contact_normal_object)
        R_w = np.asarray(wrist_rotation, dtype=np.float64)
        p_w = np.asarray(wrist_position, dtype=np.float64)
        p_re = p_w + R_w @ self.tool_from_rigid_end
        R_x = R_c.T @ R_w  # the rigid end's axes are the tool frame's
        X = np.concatenate([R_c.T @ (p_re - p_c), matrix_to_rotvec(R_x)])
        edges = p_o + self.edge_points_object @ R_o.T
        return BlockState(angle, R_o, p_o, R_c, p_c, R_w, p_w, p_re, edges, X, float(contact_offset))

    def offset_column(self, s: BlockState) -> tuple[Array, Array]:
        """``dX/d(offset)`` and ``dxi/d(offset)`` (6 each): the lip moving along the face normal."""
        column = np.zeros(6)
        column[0:3] = -s.contact_rotation.T @ (s.object_rotation @ self.contact_normal_object)
        return column, column.copy()

    # ------------------------------------------------------------------ Jacobians
    def displacement_jacobians(self, s: BlockState) -> tuple[Array, Array]:
        """``(J_X, J_xi)``, each 6 x 12 (see the module docstring)."""
        Rt = s.contact_rotation.T
        # p = R_c^T (p_re - p_c):  dp = R_c^T (v_r - [p_re - p_w]x w_r - v_o + [p_re - p_o]x w_o)
        A = Rt @ skew(s.rigid_end_position - s.object_position)
        B = Rt @ skew(s.rigid_end_position - s.wrist_position)
        # relative spatial angular velocity in the contact frame: xi_w = R_c^T (w_r - w_o)
        C = left_jacobian_inverse(s.X[3:]) @ Rt  # rotation-vector rate dr = J_l^-1 xi_w
        S = skew(s.X[:3]) @ Rt  # twist at the lip centre: xi_v = dp + [p]x xi_w
        J_X = np.zeros((6, 12))
        J_X[0:3, 0:3] = -Rt
        J_X[0:3, 3:6] = A
        J_X[0:3, 6:9] = Rt
        J_X[0:3, 9:12] = -B
        J_X[3:6, 3:6] = -C
        J_X[3:6, 9:12] = C
        J_xi = J_X.copy()
        J_xi[0:3, 3:6] = A - S
        J_xi[0:3, 9:12] = S - B
        J_xi[3:6, 3:6] = -Rt
        J_xi[3:6, 9:12] = Rt
        return J_X, J_xi

    def edge_velocity_rows(self, s: BlockState) -> Array:
        """Independent rows (5 x 6, on v_o) of eq. 4/11: both pivot-edge ends stay put.

        Each end's velocity is ``v_o + w_o x (e - p_o) = v_o - [e - p_o]x w_o``; the
        second end's velocity along the edge (y) repeats the first's, so it is left out.
        """
        (ax, ay, az), (bx, by, bz) = (s.edge_points - s.object_position).tolist()
        return np.array([
            [1.0, 0.0, 0.0, 0.0, az, -ay],
            [0.0, 1.0, 0.0, -az, 0.0, ax],
            [0.0, 0.0, 1.0, ay, -ax, 0.0],
            [1.0, 0.0, 0.0, 0.0, bz, -by],
            [0.0, 0.0, 1.0, by, -bx, 0.0],
        ])

    def object_wrench_map(self, s: BlockState) -> Array:
        """``T_o`` (6 x 12) of eq. 13: the net wrench on the block about its centre, task frame.

        The force vector is ``lambda = (f_1, f_2, W_c)``: the table's force on each
        pivot-edge end (task frame) and the cup's wrench on the block (contact frame,
        about the lip centre).
        """
        (ax, ay, az), (bx, by, bz) = (s.edge_points - s.object_position).tolist()
        T = np.array([
            [1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0],
            [0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0, 0, 0, 0, 0, 0],
            [0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0, 0, 0, 0, 0, 0],
            [0.0, -az, ay, 0.0, -bz, by, 0, 0, 0, 0, 0, 0],
            [az, 0.0, -ax, bz, 0.0, -bx, 0, 0, 0, 0, 0, 0],
            [-ay, ax, 0.0, -by, bx, 0.0, 0, 0, 0, 0, 0, 0],
        ], dtype=np.float64)
        R_c = s.contact_rotation
        T[0:3, 6:9] = R_c
        T[3:6, 6:9] = skew(s.contact_position - s.object_position) @ R_c
        T[3:6, 9:12] = R_c
        return T

    def gravity_wrench(self) -> Array:
        """``G^o`` of eq. 13: the block's weight, at its centre (task frame)."""
        return np.array([0.0, 0.0, -self.weight, 0.0, 0.0, 0.0])

    def potential_energy_row(self) -> Array:
        """Gradient of the block's potential energy over v (eq. 6's ``m g J_h Omega``)."""
        row = np.zeros(12)
        row[2] = self.weight
        return row

    def step(self, s: BlockState, v: ArrayLike) -> tuple[float, Array, Array]:
        """Eq. 3: the new tilt angle and wrist pose after a generalized velocity v."""
        v = np.asarray(v, dtype=np.float64)
        wrist_position = s.wrist_position + v[6:9]
        wrist_rotation = rotvec_to_matrix(v[9:12]) @ s.wrist_rotation
        return s.angle + float(v[4]), wrist_position, wrist_rotation


def wrist_twist(position: ArrayLike, rotation: ArrayLike, new_position: ArrayLike,
                new_rotation: ArrayLike) -> Array:
    """The wrist's (v, w) between two poses in Ω's coordinates (``R' = exp([w]) R``)."""
    R_delta = np.asarray(new_rotation) @ np.asarray(rotation).T
    return np.concatenate([np.asarray(new_position) - np.asarray(position), matrix_to_rotvec(R_delta)])
