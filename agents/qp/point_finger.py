"""The QP agent with a rigid point finger instead of the suction cup (Sec. 7.4's comparison).

Estimation. With a rigid finger the contact constraints alone fix the block's pose
(Sec. 5 without the elastic term): the tip's sphere (radius r) sticks to the top face
and the block turns about its nominal pivot edge. The tip's centre is where the wrist
puts it, moved by the tip's deflection ``q = F_reading / k`` (the F/T reading is the
finger's push on the robot, so the deflection follows from it and the tip stiffness).
In the block's frame, relative to the pivot edge, that centre sits at ``(u, h + r)``,
``u = d - a/2`` plus the sphere's rolling ``r (alpha - theta)`` (alpha the wrist's turn
about y since the start); the direction of the centre from the edge then gives the
tilt. The direction, not the distance: the contact's and table's own compliance
shorten the distance by a fraction of a millimetre, which would move u by five times
as much. While the finger does not touch (normal force below ``contact_force``) the
estimate holds.

Control. The QP of :mod:`agents.qp.controller` with the finger's contact in place of
the cup's: variables ``v = (v_o, v_r)`` (12) and ``lambda = (f_1, f_2, f_c)`` (9), f_c the
finger's force on the block in the face's contact frame (z into the block). It
minimises eq. 17 (ΔE of eq. 6 with the tip's spring energy, C_rot of eq. 15, C_ct of
eq. 16, regularisation) subject to the tilt goal (eq. 1), the edge's cones and
thresholds (eq. 9, 10), the finger's cone with a non-negative normal force (eq. 9, 10:
push only; in place of the seal's bounds, eq. 8), the edge's velocity rows (eq. 11),
the wrist's bounds (eq. 12), the block's force balance (eq. 13) and the tip's force
balance (eq. 14 with ``K = k I``): ``f_c = F^(t) + k Δδ``, ``Δδ`` the change of the tip's
deflection, the motion of the finger's material point at the contact (moving with the
wrist) relative to the block's. Infeasible: the agent holds.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import cvxpy as cp
import numpy as np
from numpy.typing import NDArray

from agents.qp.config import ControlQPConfig, PointFingerConfig, QPAgentConfig
from agents.qp.controller import ContactSchedule
from agents.qp.effector import EffectorQP
from agents.qp.fast_qp import CompiledQP, QPResult
from agents.qp.kinematics import BlockState, BlockTiltKinematics
from suction_gym.mechanics.contact import octagon_directions
from suction_gym.mechanics.rotations import matrix_to_rotvec, quat_to_matrix, skew
from suction_gym.tasks import Task

Array = NDArray[np.float64]


def finger_friction(task: Task, config: PointFingerConfig) -> float:
    """The finger cone's coefficient (eq. 9) the controller uses."""
    if config.friction is not None:
        return float(config.friction)
    if task.finger_friction <= 0.0:
        raise ValueError("the task has no point finger (task.effector must be 'point_finger')")
    return float(config.friction_scale * task.finger_friction)


def finger_stiffness(task: Task, config: PointFingerConfig) -> float:
    """Eq. 14's tip stiffness, N/m."""
    k = float(task.finger_stiffness if config.stiffness is None else config.stiffness)
    if k <= 0.0:
        raise ValueError("the point finger's stiffness must be positive (task.finger_stiffness or config)")
    return k


@dataclass
class FingerEstimate:
    """One estimation step."""

    angle: float
    state: BlockState  # contact_position / contact_rotation: the finger's contact on the face
    force: Array  # the finger's measured force on the block, contact frame (z: normal push)
    contact_offset: float  # where the finger touches, from the centre towards the pivot edge, m
    in_contact: bool


class PointFingerEstimator:
    """The tilt from the wrist pose and the tip's deflection (see the module docstring)."""

    def __init__(self, kinematics: BlockTiltKinematics, task: Task, config: PointFingerConfig) -> None:
        self.kin = kinematics
        self.config = config
        a, _, h = (float(v) for v in task.block_size)
        self.a, self.h = a, h
        self.radius = float(task.finger_radius)
        self.stiffness = finger_stiffness(task, config)
        # the tip's centre in the tool frame at rest: the tip touches the lip plane
        self.tip_centre_tool = np.array([0.0, 0.0, task.contact_to_tool_distance - self.radius])
        self.pivot = kinematics.pivot
        self.angle = 0.0
        self.offset0 = float(task.finger_offset)
        self.contact_offset = self.offset0

    def reset(self, angle: float = 0.0, contact_offset: float | None = None) -> None:
        """New episode: the block rests flat, the finger at its nominal place (or ``contact_offset``)."""
        self.angle = float(angle)
        if contact_offset is not None:
            self.offset0 = float(contact_offset)
        self.contact_offset = self.offset0

    def update(self, wrist_position: Array, wrist_rotation: Array, reading: Array) -> FingerEstimate:
        """One step: the tilt and contact point from the tip's centre (task frame)."""
        R_w = np.asarray(wrist_rotation, dtype=np.float64)
        deflection = np.asarray(reading[:3], dtype=np.float64) / self.stiffness  # q = F_reading / k, tool frame
        centre = np.asarray(wrist_position, dtype=np.float64) + R_w @ (self.tip_centre_tool + deflection)
        force_tool = -np.asarray(reading[:3], dtype=np.float64)  # the finger's push on the block
        R_o, _ = self.kin.object_pose(self.angle)
        normal = float((R_o @ np.array([0.0, 0.0, -1.0])) @ (R_w @ force_tool))  # along the face's inward normal
        in_contact = normal >= self.config.contact_force
        if in_contact:
            dx, dz = centre[0] - self.pivot[0], centre[2] - self.pivot[2]
            w = self.h + self.radius
            # the wrist's turn about +y since the start (the tool frame's x axis in the x-z plane)
            alpha = math.atan2(-R_w[2, 0], R_w[0, 0])
            angle = self.angle
            for _ in range(3):  # u depends weakly on the tilt through the rolling
                u = self.offset0 - self.a / 2.0 + self.radius * (alpha - angle)
                # the block's rotation about +y maps (u, w) to (dx, dz): theta = atan2(w, u) - atan2(dz, dx)
                angle = math.atan2(w, u) - math.atan2(dz, dx)
            self.angle = min(max(angle, 0.0), math.pi / 2.0)
            self.contact_offset = self.a / 2.0 + u
        state = self.state(wrist_position, R_w, centre[1])
        force = state.contact_rotation.T @ (R_w @ force_tool)
        return FingerEstimate(self.angle, state, force, self.contact_offset, bool(in_contact))

    def state(self, wrist_position: Array, wrist_rotation: Array, y: float = 0.0) -> BlockState:
        """The geometry at the estimate: the contact point on the top face at the estimated offset."""
        s = self.kin.state(self.angle, wrist_position, wrist_rotation)
        R_o, p_o = s.object_rotation, s.object_position
        contact = p_o + R_o @ np.array([self.contact_offset, y, self.h / 2.0])
        return dataclasses.replace(s, contact_position=contact)


@dataclass
class FingerPlan:
    """One control step's plan."""

    velocity: Array | None  # v (12)
    forces: Array | None  # lambda (9): f_1, f_2 (task frame), f_c (contact frame)
    goal: float
    normal_force: float
    result: QPResult


class PointFingerController(ContactSchedule):
    """The control QP with a point-finger contact (see the module docstring)."""

    def __init__(self, kinematics: BlockTiltKinematics, task: Task, config: ControlQPConfig,
                 finger: PointFingerConfig) -> None:
        self.kin = kinematics
        self.config = config
        self.finger_config = finger
        self.friction = float(task.friction if config.friction is None else config.friction)
        self.finger_friction = finger_friction(task, finger)
        self.stiffness = finger_stiffness(task, finger)
        self.velocity_bound = np.asarray(task.action_scale, dtype=np.float64) * config.velocity_bound_fraction
        v = cp.Variable(12, name="v")
        lam = cp.Variable(9, name="lambda")
        self.v, self.lam = v, lam
        self.p_edge = cp.Parameter((5, 6), name="edge_rows")
        self.p_goal = cp.Parameter(name="goal")
        self.p_To = cp.Parameter((6, 9), name="T_o")
        self.p_kJ = cp.Parameter((3, 12), name="k_Jd")
        self.p_sJ = cp.Parameter((3, 12), name="sqrt_k_Jd")
        self.p_F = cp.Parameter(3, name="F")
        self.p_linear = cp.Parameter(12, name="linear_cost")
        self.p_rot = cp.Parameter(3, name="rotation_linear")
        self.p_dlam = cp.Parameter(9, name="force_change_linear")
        self.p_threshold = cp.Parameter(nonneg=True, name="normal_threshold")
        directions = octagon_directions()
        gravity = kinematics.gravity_wrench()
        w_edge, w_force, _ = config.force_change_weight
        self.q_dlam = np.array([w_edge] * 6 + [w_force] * 3)
        r_edge, r_force, _ = config.force_weight
        q_lam = np.array([r_edge] * 6 + [r_force] * 3)
        r_lin, r_ang = config.velocity_weight
        q_v = np.array([1e-4] * 6 + [r_lin] * 3 + [r_ang] * 3)
        self.w_rot = float(config.rotation_weight)
        follow = float(config.rotation_follow)
        mu, mu_f, vb = self.friction, self.finger_friction, self.velocity_bound
        cost = (
            # eq. 6: m g Δh + F . Δδ + ½ k |Δδ|^2, the tip's spring energy
            self.p_linear @ v + 0.5 * cp.sum_squares(self.p_sJ @ v)
            # eq. 15: (R v_r - w_r)^T Q_w (R v_r - w_r)
            + self.w_rot * cp.sum_squares(v[9:12] - follow * v[3:6]) - 2.0 * self.p_rot @ (v[9:12] - follow * v[3:6])
            + cp.quad_form(lam, np.diag(self.q_dlam)) - 2.0 * self.p_dlam @ lam  # eq. 16 (constant dropped)
            + cp.quad_form(v, np.diag(q_v)) + cp.quad_form(lam, np.diag(q_lam))  # eq. 17 regularisation
        )
        self.constraints = [
            v[4] == self.p_goal,  # eq. 1: the tilt rate about the edge
            mu * lam[2] >= directions @ lam[0:2],  # eq. 9: edge end 1
            mu * lam[5] >= directions @ lam[3:5],  # eq. 9: edge end 2
            lam[2] >= self.p_threshold,  # eq. 10
            lam[5] >= self.p_threshold,  # eq. 10
            mu_f * lam[8] >= directions @ lam[6:8],  # eq. 9 at the finger, in place of the seal's eq. 8
            lam[8] >= finger.min_normal_force,  # eq. 10 at the finger: push only
            self.p_edge @ v[0:6] == 0,  # eq. 11
            v[6:12] <= vb,  # eq. 12
            v[6:12] >= -vb,  # eq. 12
            self.p_To @ lam + gravity == 0,  # eq. 13
            lam[6:9] == self.p_F + self.p_kJ @ v,  # eq. 14: f_c = F^(t) + k Δδ, Δδ = J_d v
        ]
        self.problem = cp.Problem(cp.Minimize(cost), self.constraints)
        self.qp = CompiledQP(self.problem, {"v": v, "lambda": lam})
        self.previous_forces: Array | None = None
        self.initial_wrist_rotation: Array | None = None
        self._energy_row = kinematics.potential_energy_row()
        self._threshold = float(config.normal_force)

    def deflection_jacobian(self, s: BlockState) -> Array:
        """``J_d`` (3 x 12): the finger's material point at the contact relative to the block's, contact frame.

        ``Δδ = R_c^T ((v_r + w_r x (c - p_w)) - (v_o + w_o x (c - p_o)))``.
        """
        Rt = s.contact_rotation.T
        c = s.contact_position
        J = np.zeros((3, 12))
        J[:, 0:3] = -Rt
        J[:, 3:6] = Rt @ skew(c - s.object_position)
        J[:, 6:9] = Rt
        J[:, 9:12] = -Rt @ skew(c - s.wrist_position)
        return J

    def object_wrench_map(self, s: BlockState) -> Array:
        """``T_o`` (6 x 9) of eq. 13 for the edge forces and the finger's force (contact frame)."""
        return self.kin.object_wrench_map(s)[:, 0:9]

    def plan(self, s: BlockState, F: Array, reference: float, backend: str = "daqp",
             fallback: str | None = None) -> FingerPlan:
        """Solve the control QP at state s (finger contact at ``s.contact_position``) towards ``reference``."""
        c = self.config
        max_step = np.deg2rad(c.max_goal_step_deg)
        goal = min(max(reference - s.angle, -max_step), max_step)
        previous = self.previous_forces
        f = self.finger_config
        tolerance = f.preload_tolerance if s.angle < np.deg2rad(f.preload_angle_deg) else f.reload_tolerance
        if previous is None or np.linalg.norm(F - previous[6:9]) > tolerance * np.linalg.norm(previous[6:9]):
            goal = 0.0  # press first: the block rides on its edge only once the finger loads it (eq. 1 held)
        J = self.deflection_jacobian(s)
        self.qp.set(self.p_goal, goal)
        self.qp.set(self.p_edge, self.kin.edge_velocity_rows(s))
        self.qp.set(self.p_To, self.object_wrench_map(s))
        self.qp.set(self.p_kJ, self.stiffness * J)
        self.qp.set(self.p_sJ, math.sqrt(self.stiffness) * J)
        self.qp.set(self.p_F, F)
        self.qp.set(self.p_linear, self._energy_row + J.T @ F)
        assert self.initial_wrist_rotation is not None, "call reset() first"
        back = np.zeros(3)
        if c.rotation_gain:
            back = -c.rotation_gain * matrix_to_rotvec(s.wrist_rotation @ self.initial_wrist_rotation.T)
        self.qp.set(self.p_rot, self.w_rot * back)  # eq. 15
        if previous is None:
            previous = np.concatenate([[0.0, 0.0, 0.5 * self.kin.weight] * 2, F])
        previous = previous.copy()
        previous[6:] = F  # the finger's last force is measured
        self.qp.set(self.p_dlam, self.q_dlam * previous)
        self._threshold = self.threshold(s.angle)
        self.qp.set(self.p_threshold, self._threshold)
        result = self.qp.solve(backend)
        if not result.ok and fallback is not None and fallback != backend:
            result = self.qp.solve(fallback)
        if not result.ok:
            return FingerPlan(None, None, goal, self._threshold, result)
        self.previous_forces = result.values["lambda"]
        return FingerPlan(result.values["v"], result.values["lambda"], goal, self._threshold, result)

    def constraint_violation(self, velocity: Array, forces: Array) -> float:
        """Largest violation of any constraint at (v, lambda), evaluated by cvxpy."""
        self.qp.sync_parameters()
        self.v.value, self.lam.value = velocity, forces
        return max(float(np.max(np.abs(c.violation()), initial=0.0)) for c in self.constraints)


class PointFingerQP(EffectorQP):
    """The QP agent's point-finger strategy: the geometric estimator and the finger's control QP."""

    def __init__(self, kinematics: BlockTiltKinematics, task: Task, config: QPAgentConfig) -> None:
        self.config = config
        self.estimator = PointFingerEstimator(kinematics, task, config.point_finger)
        self.controller = PointFingerController(kinematics, task, config.controller, config.point_finger)

    def reset(self, task: Task) -> None:
        self.estimator.reset(0.0, task.finger_offset)
        self.controller.reset(quat_to_matrix(task.initial_wrist_quat))

    def estimate(self, wrist_position: Array, wrist_rotation: Array, reading: Array) -> FingerEstimate:
        return self.estimator.update(wrist_position, wrist_rotation, reading)

    def plan(self, estimate: FingerEstimate, reference: float) -> FingerPlan:
        cfg = self.config
        return self.controller.plan(estimate.state, estimate.force, reference, cfg.backend, cfg.fallback)

    def report(self, estimate: FingerEstimate, plan: FingerPlan) -> dict[str, Any]:
        return {
            "estimated_contact_offset": estimate.contact_offset,
            "in_contact": estimate.in_contact,
            "contact_wrench": estimate.force,
            "planned_finger_force": None if plan.forces is None else plan.forces[6:9],
            "estimator_status": "geometric",
            "estimator_solve_time": 0.0,
        }
