"""The robust control QP (paper Sec. 6): wrist motion and contact forces for one step.

Variables: the generalized velocity ``v = (v_o, v_r)`` (12, :mod:`agents.qp.kinematics`)
and the contact forces ``lambda = (f_1, f_2, W_c)`` (12): the table's force on each
end of the pivot edge (task frame) and the cup's wrench on the block (contact frame,
about the lip). The QP minimises (eq. 17)

    ΔE(v) + C_rot + C_ct + v^T Q_vc v + lambda^T Q_lambda lambda

with ΔE of eq. 6, C_rot of eq. 15 and C_ct of eq. 16, subject to the tilt goal (eq. 1),
the octagonal friction cones (eq. 9) and normal-force threshold (eq. 10) at both edge
ends, the seal's wrench limits (eq. 8: ``A W_c <= (1 - margin) b``, the ring-of-contacts
model of the task), the edge's velocity constraints (eq. 11, independent rows only),
the wrist's velocity bounds (eq. 12), the block's force balance (eq. 13) and the cup's
(eq. 14: ``W_c = K J_X v + W^(t)``, the measured wrench plus the local model's change).
Written once in cvxpy with Parameters (DPP) and compiled once per episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from numpy.typing import NDArray

from agents.qp.config import ControlQPConfig
from agents.qp.fast_qp import CompiledQP, QPResult
from agents.qp.kinematics import BlockState, BlockTiltKinematics
from agents.qp.local_model import LocalCupModel
from suction_gym.mechanics.contact import octagon_directions
from suction_gym.mechanics.rotations import matrix_to_rotvec, skew
from suction_gym.tasks import Task

Array = NDArray[np.float64]
#: DAQP's status for a primal infeasible problem.
DAQP_INFEASIBLE = "daqp_exitflag_-1"




@dataclass
class ControlPlan:
    """One control step's plan."""

    velocity: Array | None  # v (12)
    forces: Array | None  # lambda (12)
    goal: float  # planned tilt increment of the problem solved (eq. 1), rad
    normal_force: float  # threshold of the problem solved (eq. 10), N
    result: QPResult
    friction: float = 1.0  # the cones' coefficient of the problem solved (eq. 9)
    degradation: str = "none"  # "none" or one of agents.qp.agent.DEGRADATIONS: which problem gave it
    cone_violation: float = 0.0  # N: the soft cones' largest slack (eq. 9 violated by it); 0 for the hard cones


class ContactSchedule:
    """What both control QPs (suction cup, point finger) keep between steps.

    Subclasses set ``config`` (a :class:`ControlQPConfig`), ``previous_forces`` and
    ``initial_wrist_rotation``.
    """

    config: ControlQPConfig
    previous_forces: Array | None
    initial_wrist_rotation: Array | None

    def reset(self, wrist_rotation: Array) -> None:
        """New episode: forget the previous forces, remember the wrist's start orientation."""
        self.previous_forces = None
        self.initial_wrist_rotation = np.asarray(wrist_rotation, dtype=np.float64).copy()
        self._preload_run = 0  # the flat block's QP's steps in a row

    def threshold(self, angle: float) -> float:
        """Eq. 10's normal-force threshold at a tilt angle."""
        c = self.config
        return c.late_normal_force if angle >= math.radians(c.late_angle_deg) else c.normal_force  # = np.deg2rad


class TiltController(ContactSchedule):
    """The control QP (see the module docstring)."""

    def __init__(self, kinematics: BlockTiltKinematics, task: Task, config: ControlQPConfig) -> None:
        self.kin = kinematics
        self.config = config
        told = float(task.friction if config.friction is None else config.friction)
        mu = told * (1.0 - config.friction_margin)  # eq. 9's coefficient: the told friction less the margin
        self.told_friction = told
        self.margin_friction = mu  # the cones with the margin (the agent may plan at the told friction instead)
        self.friction = mu
        self.velocity_bound = np.asarray(task.action_scale, dtype=np.float64) * config.velocity_bound_fraction
        v = cp.Variable(12, name="v")
        lam = cp.Variable(12, name="lambda")
        self.v, self.lam = v, lam
        self.p_edge = cp.Parameter((5, 6), name="edge_rows")
        self.p_goal = cp.Parameter(name="goal")
        self.p_To = cp.Parameter((6, 12), name="T_o")
        self.p_KJ = cp.Parameter((6, 12), name="K_JX")
        self.p_W = cp.Parameter(6, name="W")
        self.p_linear = cp.Parameter(12, name="linear_cost")
        self.p_LJ = cp.Parameter((6, 12), name="L_JX")
        self.p_rot = cp.Parameter(3, name="rotation_linear")
        self.p_dlam = cp.Parameter(12, name="force_change_linear")
        self.p_threshold = cp.Parameter(nonneg=True, name="normal_threshold")
        self.p_torsion = cp.Parameter(12, name="torsion_row")
        self.p_mu = cp.Parameter(nonneg=True, name="friction")

        seal = task.seal
        seal_A = np.asarray(seal.A, dtype=np.float64)
        seal_b = np.asarray(seal.b, dtype=np.float64) * (1.0 - config.seal_margin)
        self.seal_rows = (seal_A, seal_b)  # eq. 8's rows, for the condensed solve (agents.qp.condensed)
        directions = octagon_directions()
        gravity = kinematics.gravity_wrench()
        w_edge, w_force, w_torque = config.force_change_weight
        self.q_dlam = np.array([w_edge] * 6 + [w_force] * 3 + [w_torque] * 3)
        r_edge, r_force, r_torque = config.force_weight
        q_lam = np.array([r_edge] * 6 + [r_force] * 3 + [r_torque] * 3)
        r_lin, r_ang = config.velocity_weight
        q_v = np.array([1e-4] * 6 + [r_lin] * 3 + [r_ang] * 3)
        w_rot = float(config.rotation_weight)
        self.w_rot = w_rot
        follow = float(config.rotation_follow)
        vb = self.velocity_bound
        cost = (
            self.p_linear @ v + 0.5 * cp.sum_squares(self.p_LJ @ v)  # eq. 6: ΔE = m g Δh + W^T Δxi + ½ Δxi^T H Δxi
            # eq. 15: (R v_r - w_r)^T Q_w (R v_r - w_r), w_r = follow * w_o + the rotation back to the start
            + w_rot * cp.sum_squares(v[9:12] - follow * v[3:6]) - 2.0 * self.p_rot @ (v[9:12] - follow * v[3:6])
            + cp.quad_form(lam, np.diag(self.q_dlam)) - 2.0 * self.p_dlam @ lam  # eq. 16 (constant dropped)
            + cp.quad_form(v, np.diag(q_v)) + cp.quad_form(lam, np.diag(q_lam))  # eq. 17 regularisation
        )
        variables = {"v": v, "lambda": lam}
        cone_1, cone_2 = self.p_mu * lam[2], self.p_mu * lam[5]
        self.p_slack_max: cp.Parameter | None = None
        if config.cone_slack_weight is not None:
            # the soft cones of the last retry: eq. 9 violated by at most p_slack_max (0: the hard cones)
            slack = cp.Variable(2, name="cone_slack")
            self.p_slack_max = cp.Parameter(nonneg=True, name="cone_slack_max")
            cost = cost + config.cone_slack_weight * cp.sum(slack) + 1e-6 * cp.sum_squares(slack)
            cone_1, cone_2 = cone_1 + slack[0], cone_2 + slack[1]
            variables["cone_slack"] = slack
        constraints = [
            v[4] == self.p_goal,  # eq. 1: S_v v = v_goal, the tilt rate about the edge
            cone_1 >= directions @ lam[0:2],  # eq. 9: mu f_z > d_k . (f_x, f_y), edge end 1 (+ the soft slack)
            cone_2 >= directions @ lam[3:5],  # eq. 9: edge end 2
            lam[2] >= self.p_threshold,  # eq. 10: normal force threshold
            lam[5] >= self.p_threshold,  # eq. 10
            seal_A @ lam[6:12] <= seal_b,  # eq. 8: the seal's wrench limits
            self.p_edge @ v[0:6] == 0,  # eq. 11: J_Phi Omega v = 0 (independent rows)
            v[6:12] <= vb,  # eq. 12: velocity bounds
            v[6:12] >= -vb,  # eq. 12
            self.p_To @ lam + gravity == 0,  # eq. 13: force balance on the block
            lam[6:12] == self.p_KJ @ v + self.p_W,  # eq. 14: lambda_c = K J_X v + T_c W^(t)
        ]
        if config.max_push_force is not None:
            constraints.append(lam[8] <= config.max_push_force)  # a crush limit on the cup's push
        if config.planar_wrist:
            constraints.append(v[[7, 9, 11]] == 0)  # the wrist stays in the tilt's plane
        if config.fixed_torsion:
            # the cup is 5-D compliant (Sec. 7.1): its twist about the contact normal does not change
            constraints.append(self.p_torsion @ v == 0)
        if self.p_slack_max is not None:
            constraints += [slack >= 0, slack <= self.p_slack_max]
        self.p_JX: cp.Parameter | None = None
        trust: list[cp.Constraint] = []
        if config.displacement_step is not None:
            # the local cup model's neighbourhood: the cup's displacement changes by at most this per step
            d_t, d_r = config.displacement_step
            self._trust = np.array([d_t] * 3 + [d_r] * 3)
            self.p_JX = cp.Parameter((6, 12), name="J_X")
            self.p_trust = cp.Parameter(6, nonneg=True, name="displacement_step")
            trust = [self.p_JX @ v <= self.p_trust, self.p_JX @ v >= -self.p_trust]
            constraints += trust
        self.constraints = constraints
        self.problem = cp.Problem(cp.Minimize(cost), constraints)
        self.qp = CompiledQP(self.problem, variables)
        self.preload_qp: CompiledQP | None = None
        #: whether an infeasible QP is retried (then a certified infeasibility skips the fallback backend)
        self.retries = bool(config.threshold_relaxation or config.step_fractions or config.preload_weight is not None
                            or config.cone_slack_weight is not None or config.displacement_step_relaxation)
        if config.preload_weight is not None:
            # the flat block on its face (a second contact mode): the far bottom edge's ends carry
            # forces too, the block does not move, and the plan unloads the far edge (see plan())
            far = cp.Variable(6, name="far_edge_forces")
            self.p_Tfar = cp.Parameter((6, 6), name="T_far")
            preload_cost = cost + config.preload_weight * (far[2] + far[5]) + 1e-6 * cp.sum_squares(far)
            preload_constraints = [
                v[0:6] == 0,  # the block stays flat
                self.p_mu * lam[2] >= directions @ lam[0:2],  # eq. 9 at the pivot edge's ends
                self.p_mu * lam[5] >= directions @ lam[3:5],
                self.p_mu * far[2] >= directions @ far[0:2],  # eq. 9 at the far edge's ends
                self.p_mu * far[5] >= directions @ far[3:5],
                lam[2] >= self.p_threshold, lam[5] >= self.p_threshold,  # eq. 10: the pivot edge stays loaded
                far[2] >= 0, far[5] >= 0,  # the far edge presses, or lets go
                seal_A @ lam[6:12] <= seal_b,  # eq. 8
                v[6:12] <= vb,  # eq. 12
                v[6:12] >= -vb,
                self.p_To @ lam + self.p_Tfar @ far + gravity == 0,  # eq. 13 with both edges
                lam[6:12] == self.p_KJ @ v + self.p_W,  # eq. 14
            ]
            if config.max_push_force is not None:
                preload_constraints.append(lam[8] <= config.max_push_force)
            if config.planar_wrist:
                preload_constraints.append(v[[7, 9, 11]] == 0)
            if config.fixed_torsion:
                preload_constraints.append(self.p_torsion @ v == 0)
            preload_constraints += trust
            self.preload_problem = cp.Problem(cp.Minimize(preload_cost), preload_constraints)
            self.preload_qp = CompiledQP(self.preload_problem, {"v": v, "lambda": lam, "far": far})
            far_object = np.asarray(kinematics.edge_points_object, dtype=np.float64) * np.array([-1.0, 1.0, 1.0])
            self._far_edge_object = far_object
        self.previous_forces: Array | None = None
        self.initial_wrist_rotation: Array | None = None
        self._preload_run = 0
        self._threshold = float(config.normal_force)
        self._energy_row = kinematics.potential_energy_row()
        #: the cup's stiffness over the model's (estimator.preload_stiffness): eq. 14's slope scaled by it
        self.stiffness_scale = 1.0

    def set_parameters(self, s: BlockState, W: Array, local: LocalCupModel, reference: float) -> float:
        """Write the parameters for state s, measured wrench W and the local cup model; returns the goal."""
        kin, c = self.kin, self.config
        J_X, J_xi = kin.displacement_jacobians(s)
        max_step = np.deg2rad(c.max_goal_step_deg)
        goal = min(max(reference - s.angle, -max_step), max_step)
        self.qp.set(self.p_goal, goal)
        self.qp.set(self.p_edge, kin.edge_velocity_rows(s))
        self.qp.set(self.p_To, kin.object_wrench_map(s))
        KJ = local.slope @ J_X
        self.qp.set(self.p_KJ, KJ if self.stiffness_scale == 1.0 else self.stiffness_scale * KJ)
        if self.p_JX is not None:
            self.qp.set(self.p_JX, J_X)
            self.qp.set(self.p_trust, self._trust)
        self.qp.set(self.p_torsion, J_xi[5])
        self.qp.set(self.p_W, W)
        self.qp.set(self.p_linear, self._energy_row + J_xi.T @ W)
        self.qp.set(self.p_LJ, local.cholesky @ J_xi)
        assert self.initial_wrist_rotation is not None, "call reset() first"
        back = np.zeros(3)
        if c.rotation_gain:
            back = -c.rotation_gain * matrix_to_rotvec(s.wrist_rotation @ self.initial_wrist_rotation.T)
        self.qp.set(self.p_rot, self.w_rot * back)  # eq. 15: expected rotation w_r towards the start
        previous = self.previous_forces
        if previous is None:
            previous = np.concatenate([[0.0, 0.0, 0.5 * kin.weight] * 2, W])
        previous = previous.copy()
        previous[6:] = W  # the cup's last wrench is measured
        self.qp.set(self.p_dlam, self.q_dlam * previous)
        self._threshold = self.threshold(s.angle)
        self.qp.set(self.p_threshold, self._threshold)
        self.qp.set(self.p_mu, self.friction)
        if self.p_slack_max is not None:
            self.qp.set(self.p_slack_max, 0.0)  # the hard cones
        return goal

    def plan(self, s: BlockState, W: Array, local: LocalCupModel, reference: float, backend: str = "daqp",
             fallback: str | None = None) -> ControlPlan:
        """Solve the control QP at state s towards ``reference`` (rad).

        When it is infeasible it is solved again, first with the normal-force threshold
        relaxed (``threshold_relaxation``), then with a shorter tilt step
        (``step_fractions``); then, while the block is still flat (``preload_weight``
        set, estimate below ``preload_angle_deg``), the flat block's problem is solved
        instead (:meth:`_preload`): the block rests on both bottom edges, does not move,
        and the wrist shapes the cup's wrench to unload the far edge, within every cone,
        until the tilt's problem is feasible; then (``cone_slack_weight`` set) with the edge's cones
        softened by a penalised slack of at most ``max_cone_slack``: the plan that
        violates them least, moving the forces back within them. The plan says which
        problem gave it (``degradation``, ``goal``, ``normal_force``, ``friction``,
        ``cone_violation``). None solved: ``velocity`` None, hold.
        """
        goal = self.set_parameters(s, W, local, reference)
        return self.solve_plan(s, goal, self._threshold, backend, fallback)

    def solve_plan(self, s: BlockState, goal: float, threshold: float, backend: str = "daqp",
                   fallback: str | None = None, first: QPResult | None = None) -> ControlPlan:
        """:meth:`plan` once every parameter is written, eq. 1's goal and eq. 10's threshold among them.

        ``first``: the problem's solve when the caller made it (certified infeasible: the retries follow).
        """
        c = self.config
        self._threshold = threshold
        preload_run, self._preload_run = self._preload_run, 0  # preload steps in a row (see _preload)
        result = self._solve(backend, fallback, retry=self.retries) if first is None else first
        degradation = "none"
        if not result.ok:
            for factor in c.threshold_relaxation:
                relaxed = max(factor * self._threshold, c.min_normal_force)
                if relaxed >= threshold:
                    continue
                threshold = relaxed
                self.qp.set(self.p_threshold, threshold)
                result = self._solve(backend, fallback, retry=True)
                if result.ok:
                    degradation = "threshold"
                    break
        if not result.ok:
            full_goal = goal
            for fraction in c.step_fractions:
                goal = fraction * full_goal
                self.qp.set(self.p_goal, goal)
                result = self._solve(backend, fallback, retry=True)
                if result.ok:
                    degradation = "step"
                    break
        if not result.ok and self.preload_qp is not None and s.angle < np.deg2rad(c.preload_angle_deg):
            self._preload_run = preload_run
            plan = self._preload(s, threshold, backend, fallback)
            if plan is not None:
                return plan
            self._preload_run = 0
        if not result.ok and self.p_JX is not None:
            for factor in c.displacement_step_relaxation:
                self.qp.set(self.p_trust, factor * self._trust)
                for fraction in (1.0, *c.step_fractions):
                    goal = fraction * full_goal
                    self.qp.set(self.p_goal, goal)
                    result = self._solve(backend, fallback, retry=True)
                    if result.ok:
                        break
                if result.ok:
                    degradation = "trust"
                    break
        if not result.ok and self.p_slack_max is not None and s.angle >= np.deg2rad(c.cone_slack_angle_deg):
            self.qp.set(self.p_slack_max, c.max_cone_slack)
            result = self._solve(backend, fallback, retry=True)
            if result.ok:
                degradation = "soft_cone"
        if not result.ok:
            return ControlPlan(None, None, goal, threshold, result, self.friction, "hold")
        forces = result.values["lambda"]
        self.previous_forces = forces
        violation = float(np.max(result.values["cone_slack"])) if degradation == "soft_cone" else 0.0
        return ControlPlan(result.values["v"], forces, goal, threshold, result, self.friction, degradation, violation)

    def keep_plan(self, forces: Array, threshold: float) -> None:
        """What :meth:`solve_plan` keeps of a plan its first problem gave (no retry): the forces, eq. 10's
        threshold, no preload run. For a step that solved that problem itself (:mod:`agents.qp.whole_step`)."""
        self._threshold = threshold
        self._preload_run = 0
        self.previous_forces = forces

    def _preload(self, s: BlockState, threshold: float, backend: str, fallback: str | None) -> ControlPlan | None:
        """The flat block's plan: both bottom edges hold it, the wrist shapes the cup's wrench to unload the far one."""
        qp = self.preload_qp
        assert qp is not None
        qp.copy_parameters(self.qp)  # the tilt's problem's values, its threshold the last one tried
        far = s.object_position + self._far_edge_object @ s.object_rotation.T
        T = np.zeros((6, 6))
        for end in (0, 1):
            T[0:3, 3 * end:3 * end + 3] = np.eye(3)
            T[3:6, 3 * end:3 * end + 3] = skew(far[end] - s.object_position)
        qp.set(self.p_Tfar, T)
        c = self.config
        if c.preload_friction_margin is not None:
            qp.set(self.p_mu, self.told_friction * (1.0 - c.preload_friction_margin))  # eq. 9, the flat block's cones
        if self.p_JX is not None and c.preload_displacement_step is not None:
            # the first preload step in a row at the tight bound, each next one wider, up to the preload's bound
            d_t, d_r = c.preload_displacement_step
            widest = np.array([d_t] * 3 + [d_r] * 3)
            qp.set(self.p_trust, np.minimum(self._trust * c.preload_step_growth ** self._preload_run, widest))
        result = qp.solve(backend)
        if not result.ok and result.status != DAQP_INFEASIBLE and fallback is not None and fallback != backend:
            result = qp.solve(fallback)
        if not result.ok:
            return None
        forces = result.values["lambda"]
        self.previous_forces = forces
        self._preload_run += 1
        return ControlPlan(result.values["v"], forces, 0.0, threshold, result, self.friction, "preload")

    def _solve(self, backend: str, fallback: str | None, retry: bool = False) -> QPResult:
        result = self.qp.solve(backend)
        if retry and result.status == DAQP_INFEASIBLE:
            return result  # certified infeasible, and retries follow: the fallback would only confirm it
        if not result.ok and fallback is not None and fallback != backend:
            result = self.qp.solve(fallback)
        return result

    def constraint_violation(self, velocity: Array, forces: Array) -> float:
        """Largest violation of any constraint at (v, lambda), evaluated by cvxpy."""
        self.qp.sync_parameters()
        self.v.value, self.lam.value = velocity, forces
        return max(float(np.max(np.abs(c.violation()), initial=0.0)) for c in self.constraints)
