"""State estimation of the block's tilt from wrist poses and the F/T wrench (paper Sec. 5).

At step t the estimator knows the previous estimate ``x_o^(t-1)``, the wrist's poses
``x_r^(t-1)``, ``x_r^(t)`` and the measured contact wrench ``W^(t)``. It solves one QP
for the generalized velocity ``v = (v_o, v_r)`` (eq. 3) that minimises the potential
energy of block and cup (eq. 5-7),

    ΔE(v) = m g J_h v + W^T J_xi v + ½ Δxi^T H Δxi + v^T Q_v v,

subject to the contact constraints (eq. 4): the pivot edge's ends stay put, the block
does not rotate into the table, and ``v_r`` is the wrist's measured motion. The cup
stays sealed, so its displacement follows from the two poses: ``ΔX`` is the change of
displacement linearised about the previous block pose and the *current* wrist pose,
and the elastic energy's Hessian H is taken in the twist coordinates conjugate to W,
``Δxi = G ΔX`` (:mod:`agents.qp.local_model`).

The elastic energy is expanded about the displacement the cup model gives for the
measured wrench, ``X_m = X(W^(t))``: ``ΔX = X(x_o^(t-1), x_r^(t)) + J_X,o v_o - X_m``.
Its linear term ``W^T J_xi v`` (the work of the measured wrench, ``J_xi`` being the
twist conjugate to W) then balances gravity at the true state, and the quadratic term
pulls the estimate to where the model's cup would carry the measured wrench. The
measurement thus corrects the estimate every step instead of errors accumulating
through the increments, while the contact constraints keep only physically possible
poses (Sec. 5, points 1 and 2). The local model (H, and the controller's eq. 14 slope)
is linearised at the predicted displacement ``X(x_o^(t-1), x_r^(t))`` by default, one
cup-model query shared with the controller; the continuity of the deformation (Sec. 5)
is what makes that prediction a good linearisation point.

Besides the tilt the QP estimates the contact frame's location (Sec. 3.3) along the
face normal, a slowly varying offset: a foam pad on the block or a table higher than
nominal moves the lip that way. It enters only the elastic quadratic (a fit to ``X_m``,
regularised by ``offset_regularization``), not the work term, because the block's
reaction, not the cup, balances that direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from numpy.typing import NDArray

from agents.qp.config import EstimatorConfig
from agents.qp.fast_qp import CompiledQP, QPResult
from agents.qp.kinematics import BlockState, BlockTiltKinematics, wrist_twist
from agents.qp.local_model import LocalCupModel, linearise
from suction_gym.mechanics.contact import tool_wrench_to_contact

Array = NDArray[np.float64]


@dataclass
class Estimate:
    """One estimation step's result."""

    angle: float
    state: BlockState  # geometry at the estimate and the current wrist pose
    wrench: Array  # measured contact wrench (contact frame, at the estimate)
    measured_displacement: Array  # the cup model's X for the measured wrench
    local: LocalCupModel  # the cup model linearised there
    result: QPResult | None


class TiltEstimator:
    """The estimation QP (eq. 3-7), compiled once; see the module docstring."""

    def __init__(self, kinematics: BlockTiltKinematics, config: EstimatorConfig) -> None:
        self.kin = kinematics
        self.config = config
        self.max_angle = float(np.deg2rad(config.max_angle_deg))
        #: the estimate's largest change per step, rad (inf: unbounded, the paper's)
        self.max_rate = math.inf if config.max_rate_deg is None else math.radians(config.max_rate_deg)
        v = cp.Variable(12, name="v")
        d = cp.Variable(name="offset_rate")
        self.p_vr = cp.Parameter(6, name="v_r")
        self.p_edge = cp.Parameter((5, 6), name="edge_rows")
        self.p_linear = cp.Parameter(12, name="linear_cost")
        self.p_LJ = cp.Parameter((6, 12), name="L_Jxi")
        self.p_Lc = cp.Parameter(6, name="L_offset_column")
        self.p_Ld = cp.Parameter(6, name="L_residual")
        self.p_min_rate = cp.Parameter(name="min_tilt_rate")
        self.p_offset_low = cp.Parameter(name="offset_low")
        self.p_offset_high = cp.Parameter(name="offset_high")
        q_v = np.concatenate([np.asarray(config.regularization, dtype=np.float64), np.full(6, 1e-4)])
        cost = (
            self.p_linear @ v  # eq. 6: m g Δh and the measured wrench's work W^T Δxi
            + 0.5 * cp.sum_squares(self.p_LJ @ v + self.p_Lc * d + self.p_Ld)  # eq. 6: ½ Δxi^T H Δxi, H = L^T L
            + cp.quad_form(v, np.diag(q_v))  # eq. 7: regularisation Q_v
            + config.offset_regularization * cp.square(d)  # eq. 7: the contact location changes slowly
        )
        constraints = [
            v[6:] == self.p_vr,  # v_r from the measured robot motion (Sec. 5.2)
            self.p_edge @ v[:6] == 0,  # eq. 4: the pivot edge's ends stay on the table
            v[4] >= self.p_min_rate,  # eq. 4: the block does not rotate into the table
            d >= self.p_offset_low,  # the contact location stays within its bounds
            d <= self.p_offset_high,
        ]
        self.problem = cp.Problem(cp.Minimize(cost), constraints)
        self.qp = CompiledQP(self.problem, {"v": v, "offset_rate": d})
        self.angle = 0.0
        self.contact_offset = 0.0
        self.table_offset = 0.0  # the table's height over the believed one, m (start_height: table)
        self._energy_row = kinematics.potential_energy_row()
        self._previous_wrist: tuple[Array, Array] | None = None

    def reset(self, angle: float = 0.0, contact_offset: float = 0.0, table_offset: float = 0.0) -> None:
        """Start a new episode from a known tilt (the block rests flat), contact location and table height."""
        self.angle = float(angle)
        self.contact_offset = float(contact_offset)
        self.table_offset = float(table_offset)
        self._previous_wrist = None

    def believed_wrist(self, wrist_position: Array) -> Array:
        """The wrist seen from the nominal table: a table h higher is the nominal one under a wrist h lower.

        The caller passes the wrist through this before :meth:`update` (the agent's step,
        numpy or compiled), so that every geometry is the nominal table's.
        """
        if not self.table_offset:
            return wrist_position
        return wrist_position - np.array([0.0, 0.0, self.table_offset])

    def update(self, wrist_position: Array, wrist_rotation: Array, reading: Array, model, backend: str = "daqp",
               fallback: str | None = None) -> Estimate:
        """One estimation step from the current wrist pose and F/T reading (tool frame).

        Besides the tilt, the QP estimates where the contact frame is (Sec. 3.3): the
        lip's offset along the face normal, a fit to the measured displacement with no
        work term (the block's reaction balances the cup along that direction).
        """
        kin, cfg = self.kin, self.config
        if self._previous_wrist is None:
            self._previous_wrist = (wrist_position, wrist_rotation)
        v_r = wrist_twist(*self._previous_wrist, wrist_position, wrist_rotation)
        self._previous_wrist = (wrist_position, wrist_rotation)
        result = None
        for _ in range(max(1, cfg.iterations)):
            s = kin.state(self.angle, wrist_position, wrist_rotation, self.contact_offset)
            W = tool_wrench_to_contact(reading, s.X, kin.tool_from_rigid_end)
            if cfg.linearise_at == "predicted":
                local = linearise(model, s.X, cfg.slope)
                X_m = self._measured_displacement(W, s.X, model, local)
            else:
                X_m = self._measured_displacement(W, s.X, model, None)
                local = linearise(model, X_m, cfg.slope)
            J_X, J_xi = kin.displacement_jacobians(s)
            _, offset_column = kin.offset_column(s)
            # linearised about the current wrist: ΔX = X_pred + J_X,o v_o - X_m when v_r is the measured one;
            # the elastic energy is quadratic in the twist xi = G ΔX (agents.qp.local_model)
            residual = local.twist_from_displacement @ (s.X - X_m) - J_xi[:, 6:] @ v_r
            L = local.cholesky
            self.qp.set(self.p_vr, v_r)
            self.qp.set(self.p_edge, kin.edge_velocity_rows(s))
            self.qp.set(self.p_linear, self._energy_row + J_xi.T @ W)
            self.qp.set(self.p_LJ, L @ J_xi)
            self.qp.set(self.p_Lc, L @ offset_column)
            self.qp.set(self.p_Ld, L @ residual)
            self.qp.set(self.p_min_rate, -self.angle)
            limit = cfg.max_contact_offset if cfg.estimate_contact_offset else 0.0
            self.qp.set(self.p_offset_low, -limit - self.contact_offset)
            self.qp.set(self.p_offset_high, limit - self.contact_offset)
            result = self._solve(backend, fallback)
            if not result.ok:
                break
            rate = min(max(float(result.values["v"][4]), -self.max_rate), self.max_rate)
            self.angle = min(max(self.angle + rate, 0.0), self.max_angle)
            self.contact_offset = min(max(self.contact_offset + float(result.values["offset_rate"]), -limit), limit)
            v_r = np.zeros(6)  # further iterations relinearise at the new estimate and current wrist
        s = kin.state(self.angle, wrist_position, wrist_rotation, self.contact_offset)
        W = tool_wrench_to_contact(reading, s.X, kin.tool_from_rigid_end)
        return Estimate(self.angle, s, W, X_m, local, result)

    def rest_reading(self, wrist_position: Array, wrist_rotation: Array, reading: Array,
                     contact_offset: float = 0.0) -> tuple[Array, Array]:
        """On the flat block with the lip at ``contact_offset`` (m): the cup's displacement X from the wrist pose
        and the reading's contact wrench W there (what the rest's estimates use, ``preload_stiffness``).

        A function of the rig's signals and the believed geometry alone, not of the running estimate.
        """
        s = self.kin.state(0.0, wrist_position, wrist_rotation, contact_offset)  # the premise: the block at rest
        return s.X, tool_wrench_to_contact(reading, s.X, self.kin.tool_from_rigid_end)

    def start_offset(self, wrist_position: Array, wrist_rotation: Array, reading: Array, model) -> float:
        """How far the block's top lies above the believed one, from the wrist's pose and the F/T at the start (m).

        The block rests flat. The believed geometry puts the lip on the nominal top; the cup
        model gives the displacement ``X_m`` that carries the measured wrench. The offset
        along the face's outward normal that makes the believed geometry's displacement
        ``X`` agree with ``X_m`` (least squares along ``dX/d(offset)``) is where the top
        really is: a table higher than believed, or a pad, moves it up. On the simulated
        rig the wrist stopped where the F/T read the preload; on one that moves to the
        believed start the reading differs instead: the same information either way.
        """
        s = self.kin.state(0.0, wrist_position, wrist_rotation, 0.0)
        W = tool_wrench_to_contact(reading, s.X, self.kin.tool_from_rigid_end)
        X_m = model.displacement(W)
        column, _ = self.kin.offset_column(s)
        return float(column[:3] @ (X_m[:3] - s.X[:3]) / (column[:3] @ column[:3]))

    def _measured_displacement(self, W: Array, X_pred: Array, model, local: LocalCupModel | None) -> Array:
        """The cup's displacement for the measured wrench W, near the predicted one."""
        if self.config.inverse == "newton":
            if local is None or local.wrench is None:
                local = linearise(model, X_pred, self.config.slope, with_wrench=True)
            return X_pred + np.linalg.solve(local.slope, W - local.wrench)
        return model.displacement(W)

    def _solve(self, backend: str, fallback: str | None) -> QPResult:
        result = self.qp.solve(backend)
        if not result.ok and fallback is not None and fallback != backend:
            result = self.qp.solve(fallback)
        return result
