"""The suction-cup QP agent's step on the compiled kernels: same estimate and plan, a few calls instead of hundreds.

:class:`FusedCupStep` does what :meth:`agents.qp.estimator.TiltEstimator.update` and
:meth:`agents.qp.controller.TiltController.plan` do, on the same estimator and controller
(their state: angle, contact offset, previous wrist pose and forces, the compiled QPs), with
the kinematics, the linearisation and the parameter writes in the kernels of
:mod:`agents.qp.step_kernels` and the QP data built by the compiled scatter. Per step:
one kernel call for the predicted state and wrench, the two cup-model queries (one
``stiffness``, one ``displacement``, shared by both QPs), one call for all of the
estimation QP's parameters, its DAQP solve, one call for the estimate's state and wrench,
one for all of the control QP's parameters, its solve (and the controller's retries, if
any, as on the numpy path). Configurations it does not cover (``estimator.inverse:
newton``) keep the numpy path: :func:`supports`.
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.qp import condensed
from agents.qp import step_kernels as k
from agents.qp.config import QPAgentConfig
from agents.qp.controller import ControlPlan, TiltController
from agents.qp.estimator import Estimate, TiltEstimator
from agents.qp.fast_qp import QPResult
from agents.qp.kinematics import BlockState
from agents.qp.local_model import EIG_FLOOR, LENGTH, LocalCupModel
from suction_gym.mechanics.rotations import matrix_to_rotvec

Array = NDArray[np.float64]


def supports(config: QPAgentConfig) -> bool:
    """Whether :class:`FusedCupStep` covers this configuration (else the agent keeps the numpy path)."""
    return config.estimator.inverse == "model"


def _control_condensable(controller: TiltController) -> bool:
    """Whether the control problem is the one :mod:`agents.qp.condensed` is written for."""
    variables, parameters = condensed.control_signature(controller.problem)
    c = controller.config
    optional = {"cone_slack_max": c.cone_slack_weight is not None, "J_X": c.displacement_step is not None,
                "displacement_step": c.displacement_step is not None}
    want = dict(condensed.CONTROL_PARAMETERS)
    want.update({name: shape for name, shape in condensed.CONTROL_OPTIONAL.items() if optional[name]})
    want_variables = {"v": (12,), "lambda": (12,)}
    if c.cone_slack_weight is not None:
        want_variables["cone_slack"] = (2,)
    constraints = (11 + int(c.max_push_force is not None) + int(c.planar_wrist) + int(c.fixed_torsion)
                   + 2 * int(c.cone_slack_weight is not None) + 2 * int(c.displacement_step is not None))
    return (variables == want_variables and parameters == want and len(controller.problem.constraints) == constraints
            and controller.seal_rows[0].shape[1] == 6)


def _offsets(owner: Any, names: tuple[str, ...]) -> NDArray[np.int64]:
    """Each named Parameter's start in ``owner.qp``'s parameter vector (-1: the problem has none)."""
    out = []
    for name in names:
        param = getattr(owner, name, None)
        out.append(-1 if param is None else owner.qp.parameter_offset(param))
    return np.array(out, dtype=np.int64)


class FusedCupStep:
    """Estimation and control of one step on the compiled kernels (see the module docstring).

    Args:
        estimator, controller: the agent's, whose state this step reads and updates.
        model: the cup model (a :class:`agents.qp.cup_model.LocallyLinearCupModel`).
        config: the agent's config; must be :func:`supports`-ed.
    """

    def __init__(self, estimator: TiltEstimator, controller: TiltController, model: Any,
                 config: QPAgentConfig) -> None:
        if not supports(config):
            raise ValueError("the compiled step needs estimator.inverse 'model'")
        self.estimator, self.controller, self.model, self.config = estimator, controller, model, config
        self.geometry = k.geometry_vector(estimator.kin)
        self.weight = float(estimator.kin.weight)
        self._est_at = _offsets(estimator, k.ESTIMATOR_PARAMETERS)
        self._ctl_at = _offsets(controller, k.CONTROLLER_PARAMETERS)
        self._est_params = [getattr(estimator, n) for n in k.ESTIMATOR_PARAMETERS]
        self._ctl_params = [getattr(controller, n) for n in k.CONTROLLER_PARAMETERS
                            if getattr(controller, n, None) is not None]
        estimator.qp.use_kernels()
        controller.qp.use_kernels()
        # the condensed QPs (agents.qp.condensed), where the problems are those it is written for
        self._est_condensable = condensed.estimation_signature(estimator.problem) == condensed.ESTIMATION_STRUCTURE
        #: None: the first condensed solve is still to be checked against the full problem; then whether it agreed
        self._est_condensed: bool | None = None if self._est_condensable else False
        self._est_q_v = np.concatenate([np.asarray(estimator.config.regularization, dtype=np.float64),
                                        np.full(6, 1e-4)])
        self._est_x = np.empty(14)
        self._offset_weight = float(estimator.config.offset_regularization)
        if controller.qp.condensed is None and _control_condensable(controller):
            controller.qp.condensed = condensed.CondensedControl(controller, self._ctl_at)
        # the predicted state, its wrench, the wrist's twist and the estimation step's scalars in one buffer
        self._buf = np.zeros(condensed.STEP_SIZE)
        self._state = self._buf[condensed.STEP_STATE:condensed.STEP_W]
        self._W = self._buf[condensed.STEP_W:condensed.STEP_VR]
        self._v_r = self._buf[condensed.STEP_VR:condensed.STEP_QV]
        self._buf[condensed.STEP_QV:condensed.STEP_SCALARS] = self._est_q_v
        self._scalars = self._buf[condensed.STEP_SCALARS:condensed.STEP_X]
        self._one_step = estimator.config.iterations <= 1 and estimator.config.linearise_at == "predicted"
        #: the estimation steps taken by the one-call kernel (:func:`agents.qp.condensed.estimation_step`)
        self.one_call_steps = 0
        self._max_step = float(np.deg2rad(controller.config.max_goal_step_deg))
        step = controller.config.displacement_step  # the controller's trust bound (eq. 14's neighbourhood)
        self._trust = np.zeros(6) if step is None else np.array([step[0]] * 3 + [step[1]] * 3, dtype=np.float64)
        self._default_previous = np.array([0.0, 0.0, 0.5 * controller.kin.weight] * 2 + [0.0] * 6)
        self._zeros3 = np.zeros(3)
        self._last: tuple[Estimate, Array, Array, Array] | None = None  # estimate, state, L, slope
        self._previous_wrist: tuple[Array, Array] | None = None

    def condense(self, on: bool) -> None:
        """Solve the two QPs condensed (:mod:`agents.qp.condensed`, the default where it applies) or, off, in full.

        Off is today's compiled step before the condensing, which ``scripts/bench_agent.py`` times beside it.
        """
        if not on:
            self._est_condensed = False
            self.controller.qp.condensed = None
        else:
            self._est_condensed = None if self._est_condensable else False
            if _control_condensable(self.controller):
                self.controller.qp.condensed = condensed.CondensedControl(self.controller, self._ctl_at)

    def condensed_problems(self) -> tuple[tuple[Any, ...] | None, tuple[Any, ...] | None]:
        """The last step's condensed problems: :func:`agents.qp.condensed.estimation_solve`'s arguments and
        ``daqp.solve``'s for the control QP (each None where that QP is solved in full)."""
        est = self.estimator
        estimation = None
        if self._est_condensed:
            estimation = (est.qp.parameter_vector, self._est_at, self._est_q_v, float(est.config.offset_regularization),
                          np.empty(14))
        solver = self.controller.qp.condensed
        return estimation, (None if solver is None or not solver.checked else solver.daqp_problem())

    def reset(self) -> None:
        """New episode (after the estimator's reset): no previous wrist pose."""
        self._previous_wrist = None
        self._last = None

    def _slope(self, x: Array) -> Array:
        if self.config.estimator.slope == "jacobian":
            return self.model.jacobian(x)
        return self.model.stiffness(x)

    def _linearise(self, x: Array) -> tuple[Array, Array, Array, Array, Array]:
        """(slope, L, G, Hessian, the three stacked) of the local cup model at x (fresh arrays)."""
        slope = self._slope(x)
        out = np.empty((3, 6, 6))
        k.linearise(slope, x, LENGTH, EIG_FLOOR, out[0], out[1], out[2])  # both QPs' linearise()
        return slope, out[0], out[1], out[2], out

    def estimate(self, wrist_position: Array, wrist_rotation: Array, reading: Array) -> Estimate:
        """:meth:`TiltEstimator.update` on the kernels."""
        est, cfg, model = self.estimator, self.estimator.config, self.model
        qp = est.qp
        backend, fallback = self.config.backend, self.config.fallback
        if self._previous_wrist is None:
            self._previous_wrist = (wrist_position, wrist_rotation)
        v_r = self._v_r
        k.wrist_twist(*self._previous_wrist, wrist_position, wrist_rotation, v_r)
        self._previous_wrist = (wrist_position, wrist_rotation)
        state, W, geometry, vec = self._state, self._W, self.geometry, qp.parameter_vector
        limit = cfg.max_contact_offset if cfg.estimate_contact_offset else 0.0
        result = None
        iterations = max(1, cfg.iterations)
        final = np.empty(k.STATE_SIZE + 6)
        solved = False  # by the one-call estimation step, the state at the new estimate in final
        for iteration in range(iterations):
            k.observe(geometry, est.angle, est.contact_offset, wrist_position, wrist_rotation, reading, state, W)
            X = state[k.X_AT:]
            if cfg.linearise_at == "predicted":
                X_lin = X.copy()
                slope, L, G, H, LG = self._linearise(X_lin)
                X_m = model.displacement(W)
            else:
                X_m = model.displacement(W)
                X_lin = X_m
                slope, L, G, H, LG = self._linearise(X_lin)
            if self._one_step and self._est_condensed and backend == "daqp" and not self._est_params:
                self._scalars[:] = (est.angle, est.contact_offset, limit, est.max_angle, self._offset_weight,
                                    est.max_rate)
                start = time.perf_counter()
                if condensed.estimation_step(geometry, self._buf, X_m, LG, vec, self._est_at, wrist_position,
                                             wrist_rotation, reading, final):
                    elapsed = time.perf_counter() - start
                    est.angle, est.contact_offset = float(self._scalars[0]), float(self._scalars[1])
                    x = self._buf[condensed.STEP_X:].copy()
                    result = QPResult(values={"v": x[:12], "offset_rate": x[12:13].reshape(())}, status="optimal",
                                      ok=True, backend="condensed", solve_time=elapsed, solver_time=elapsed,
                                      objective=float(x[13]))
                    solved = True
                    self.one_call_steps += 1
                    break
            else:
                k.estimator_parameters(geometry, state, W, v_r, X_m, L, G, est.angle, est.contact_offset, limit, vec,
                                       self._est_at)
            if self._est_params:  # written in place at every step from now on
                qp.mark_assigned(self._est_params)
                self._est_params = []
            result = self._solve_condensed() if backend == "daqp" and self._est_condensed is not False else None
            if result is None:
                result = qp.solve(backend)
                if not result.ok and fallback is not None and fallback != backend:
                    result = qp.solve(fallback)
                if not result.ok:
                    break
            rate = min(max(float(result.values["v"][4]), -est.max_rate), est.max_rate)
            est.angle = min(max(est.angle + rate, 0.0), est.max_angle)
            est.contact_offset = min(max(est.contact_offset + float(result.values["offset_rate"]), -limit), limit)
            if iteration + 1 < iterations:
                v_r[:] = 0.0  # further iterations relinearise at the new estimate and current wrist
        if not solved:
            k.observe(geometry, est.angle, est.contact_offset, wrist_position, wrist_rotation, reading,
                      final[:k.STATE_SIZE], final[k.STATE_SIZE:])
        s = BlockState(est.angle, final[k.R_O:k.R_O + 9].reshape(3, 3), final[k.P_O:k.P_O + 3],
                       final[k.R_C:k.R_C + 9].reshape(3, 3), final[k.P_C:k.P_C + 3],
                       final[k.R_W:k.R_W + 9].reshape(3, 3), final[k.P_W:k.P_W + 3], final[k.P_RE:k.P_RE + 3],
                       final[k.EDGES:k.EDGES + 6].reshape(2, 3), final[k.X_AT:k.X_AT + 6],
                       float(est.contact_offset))
        local = LocalCupModel(X_lin, slope, H, L, G, cfg.slope)
        estimate = Estimate(est.angle, s, final[k.STATE_SIZE:], X_m, local, result)
        self._last = (estimate, final, L, slope)
        return estimate

    def _solve_condensed(self) -> QPResult | None:
        """The estimation QP condensed and solved exactly (:func:`agents.qp.condensed.estimation_solve`), or None.

        Its first solve is checked against DAQP on the full problem; a disagreement turns it off.
        """
        est = self.estimator
        start = time.perf_counter()
        x = self._est_x
        if not condensed.estimation_solve(est.qp.parameter_vector, self._est_at, self._est_q_v,
                                          float(est.config.offset_regularization), x):
            return None
        elapsed = time.perf_counter() - start
        x = x.copy()
        result = QPResult(values={"v": x[:12], "offset_rate": x[12:13].reshape(())}, status="optimal", ok=True,
                          backend="condensed", solve_time=elapsed, solver_time=elapsed, objective=float(x[13]))
        if self._est_condensed is None:
            full = est.qp.solve_daqp()
            scale = 1.0 if not full.ok else max(1.0, float(np.max(np.abs(full.values["v"]))))
            self._est_condensed = full.ok and bool(
                np.max(np.abs(full.values["v"] - x[:12])) <= 1e-7 * scale
                and abs(float(full.values["offset_rate"]) - x[12]) <= 1e-7 * scale)
            if not self._est_condensed:
                warnings.warn("the condensed estimation QP disagrees with the full one on its first solve: the full "
                              "problem is solved from now on", stacklevel=3)
                return None
        return result

    def plan(self, estimate: Estimate, reference: float) -> ControlPlan:
        """:meth:`TiltController.plan` on the kernels, for the estimate :meth:`estimate` returned last."""
        ctl, cfg = self.controller, self.config
        if self._last is None or self._last[0] is not estimate:
            raise ValueError("FusedCupStep.plan takes the estimate its estimate() returned last")
        _, final, L, slope = self._last
        s = estimate.state
        if ctl.config.linearise_at == "estimate":
            slope, L, _, _, _ = self._linearise(s.X)
        goal = min(max(reference - s.angle, -self._max_step), self._max_step)
        previous = self._default_previous if ctl.previous_forces is None else ctl.previous_forces
        assert ctl.initial_wrist_rotation is not None, "call reset() first"
        rotation = self._zeros3
        if ctl.config.rotation_gain:
            back = -ctl.config.rotation_gain * matrix_to_rotvec(s.wrist_rotation @ ctl.initial_wrist_rotation.T)
            rotation = ctl.w_rot * back
        threshold = ctl.threshold(s.angle)
        k.controller_parameters(final[:k.STATE_SIZE], estimate.wrench, L, slope, self.weight, goal, previous,
                                ctl.q_dlam, self._trust, rotation, threshold, ctl.friction,
                                ctl.qp.parameter_vector, self._ctl_at)
        if self._ctl_params:
            ctl.qp.mark_assigned(self._ctl_params)
            self._ctl_params = []
        return ctl.solve_plan(s, goal, threshold, cfg.backend, cfg.fallback)
