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

import math
import time
import warnings
from typing import Any

import daqp
import numpy as np
from numpy.typing import NDArray

from agents.qp import condensed
from agents.qp import step_kernels as k
from agents.qp import whole_step as ws
from agents.qp.config import QPAgentConfig
from agents.qp.controller import ControlPlan, TiltController
from agents.qp.estimator import Estimate, TiltEstimator
from agents.qp.fast_qp import _DAQP_OK, QPResult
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
        # the whole step in two kernels (agents.qp.whole_step) where this configuration allows it
        c = controller.config
        self._whole_allowed = (self._one_step and config.backend == "daqp" and not config.crosscheck
                               and estimator.config.slope == "stiffness" and c.linearise_at != "estimate"
                               and not c.rotation_gain)
        #: whether the whole step is on (:meth:`whole`); ``scripts/bench_agent.py`` times the per-call step beside it
        self.whole_on = True
        #: the steps the whole step took (the others took the per-call step)
        self.whole_steps = 0
        self._whole: ws.WholeStepBuffers | None = None
        self._whole_key: tuple[int, int] | None = None
        self._whole_tare: Array | None = None
        self._whole_scale: Array | None = None
        self._whole_forces: Array | None = None
        self._wrist_in_buffers = False  # whether the last wrist pose is the buffers' (else _previous_wrist's)
        #: the whole step's first control solve when DAQP certified it infeasible (for plan(): the retries follow)
        self._first_result: QPResult | None = None
        #: None: the kernel's own DAQP call still to check against daqp.solve (the first whole step); then whether
        #: the step calls DAQP inside its kernel (else from Python)
        self._daqp_in_kernel: bool | None = None if ws.DAQP_IN_KERNEL else False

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

    @property
    def whole_buffers(self) -> ws.WholeStepBuffers | None:
        """The whole step's buffers as the last whole step left them (None before one): for benchmarks."""
        return self._whole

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
        self._wrist_in_buffers = False
        self._first_result = None

    def whole(self, on: bool) -> None:
        """Take the common step in two kernels (:mod:`agents.qp.whole_step`, the default where it applies) or,
        off, in the per-call step's dozen calls, which ``scripts/bench_agent.py`` times beside it."""
        self.whole_on = bool(on)

    def _whole_buffers(self) -> ws.WholeStepBuffers | None:
        """The whole step's buffers for the current model and condensed control QP, or None where it cannot run."""
        solver = self.controller.qp.condensed
        if not (self.whole_on and self._whole_allowed and self._est_condensed and solver is not None
                and solver.checked and not self._est_params and not self._ctl_params):
            return None
        key = (id(self.model), id(solver))
        if key != self._whole_key:
            queries = self.model.query_arguments() if hasattr(self.model, "query_arguments") else None
            if queries is None:
                self._whole_allowed = False
                return None
            self._hand_over_wrist()  # from the buffers being replaced
            est, ctl = self.estimator, self.controller
            b = ws.WholeStepBuffers(self.geometry, *queries, self._est_at, self._ctl_at, solver)
            f = b.floats
            cfg = est.config
            f[ws.F_LIMIT] = cfg.max_contact_offset if cfg.estimate_contact_offset else 0.0
            f[ws.F_MAX_ANGLE], f[ws.F_OFFSET_WEIGHT], f[ws.F_MAX_RATE] = est.max_angle, self._offset_weight, \
                est.max_rate
            c = ctl.config
            f[ws.F_WEIGHT], f[ws.F_MAX_STEP] = self.weight, self._max_step
            f[ws.F_LATE_ANGLE] = math.radians(c.late_angle_deg)  # as ContactSchedule.threshold
            f[ws.F_LATE_FORCE], f[ws.F_NORMAL_FORCE], f[ws.F_FRICTION] = c.late_normal_force, c.normal_force, \
                ctl.friction
            f[ws.F_Q_DLAM:ws.F_Q_DLAM + 12] = ctl.q_dlam
            f[ws.F_TRUST:ws.F_TRUST + 6] = self._trust
            f[ws.F_DEFAULT_PREVIOUS:ws.F_DEFAULT_PREVIOUS + 12] = self._default_previous
            f[ws.F_STEP + condensed.STEP_QV:ws.F_STEP + condensed.STEP_SCALARS] = self._est_q_v
            f[ws.F_STIFFNESS_SCALE] = 1.0
            self._whole, self._whole_key = b, key
            self._whole_tare = self._whole_forces = self._whole_scale = None
        return self._whole

    def whole_step(self, obs: Array, tare: Array, action_scale: Array) -> tuple[Any, ...] | Estimate | None:
        """The step from the observation (float64) to the unit action in one kernel call (DAQP inside it), when
        its first control problem is feasible (:mod:`agents.qp.whole_step`).

        ``tare``: the F/T reading's tare, ``action_scale``: the task's (the agent's). Returns (the action
        (float32), the step's results (:data:`agents.qp.whole_step.OUT_SIZE`: x = (v, lambda, slacks), the state
        at the new estimate and its wrench, the measured displacement...), eq. 1's goal, eq. 10's threshold, the
        kernel's and the solve's seconds); or, estimated but
        the first control problem not solved (infeasible: the retries; not condensed), the estimate, for
        :meth:`plan`; or None: the per-call step takes this step from its start (nothing of this call kept).
        The first whole step of the process calls DAQP from Python and checks the kernel's call against it.
        """
        b = self._whole_buffers()
        if b is None:
            return None
        est, ctl = self.estimator, self.controller
        f = b.floats
        f[ws.F_ANGLE], f[ws.F_OFFSET], f[ws.F_TABLE] = est.angle, est.contact_offset, est.table_offset
        f[ws.F_STIFFNESS_SCALE] = ctl.stiffness_scale
        if tare is not self._whole_tare:
            f[ws.F_TARE:ws.F_TARE + 6] = tare
            self._whole_tare = tare
        if action_scale is not self._whole_scale:
            f[ws.F_SCALE:ws.F_SCALE + 6] = action_scale
            self._whole_scale = action_scale
        forces = ctl.previous_forces
        if forces is not self._whole_forces:
            if forces is not None:
                f[ws.F_PREV_FORCES:ws.F_PREV_FORCES + 12] = forces
            f[ws.F_HAS_PREV_FORCES] = 0.0 if forces is None else 1.0
            self._whole_forces = forces
        if not self._wrist_in_buffers:
            wrist = self._previous_wrist
            if wrist is not None:
                f[ws.F_PREV_POS:ws.F_PREV_POS + 3] = wrist[0]
                f[ws.F_PREV_ROT:ws.F_PREV_ROT + 9] = np.ravel(wrist[1])
            f[ws.F_HAS_PREV] = 0.0 if wrist is None else 1.0
            self._wrist_in_buffers = True
        solver = ctl.qp.condensed
        action = np.empty(6, dtype=np.float32)
        start = time.perf_counter()
        if self._daqp_in_kernel:  # one call: DAQP too
            code = ws.step(obs, f, b.ints, est.qp.parameter_vector, ctl.qp.parameter_vector, b.work, action)
            prepared = end = time.perf_counter()
        else:  # the first step checks the kernel's DAQP call against daqp.solve
            code = ws.prepare(obs, f, b.ints, est.qp.parameter_vector, ctl.qp.parameter_vector, b.work)
            prepared = time.perf_counter()
            if code == ws.READY:
                z, _, flag, info = daqp.solve(solver.H, solver.f, solver.A, solver.upper, solver.lower, solver.sense)
                b.ints[ws.I_FLAG], b.ints[ws.I_ITERATIONS] = flag, info["iterations"]
                code = ws.NOT_SOLVED if flag not in _DAQP_OK else \
                    ws.READY if ws.finish(z, f, b.ints, b.work, action) else ws.NOT_FINITE
                if self._daqp_in_kernel is None:
                    self._check_daqp_call(b, z, flag)
            end = time.perf_counter()
        if code == ws.READY:
            out = f[ws.F_OUT:ws.F_OUT + ws.OUT_SIZE].copy()  # this step's, fresh (info keeps views of it)
            goal, threshold, angle, offset = out[ws.OUT_GOAL:ws.OUT_OFFSET + 1].tolist()
            est.angle, est.contact_offset = angle, offset
            forces = out[12:24]
            ctl.keep_plan(forces, threshold)  # the buffers have them too (finish)
            self._whole_forces = forces
            solver.condensed_solves += 1
            self.one_call_steps += 1
            self.whole_steps += 1
            self._last = None
            return action, out, goal, threshold, prepared - start, end - prepared
        if code in (ws.CONTROL_DEGENERATE, ws.NOT_SOLVED, ws.NOT_FINITE):  # estimated: the plan (its retries) follows
            estimate = self._whole_estimate(f, prepared - start)
            if code == ws.NOT_SOLVED and b.ints[ws.I_FLAG] == -1 and ctl.retries:
                # DAQP certified the first problem infeasible: the plan takes the retries from there, as solve_plan
                # would after solving it itself (condensed.CondensedControl.solve's result)
                solver.condensed_solves += 1
                self._first_result = QPResult(values=None, status="daqp_exitflag_-1", ok=False, backend="daqp",
                                              solve_time=end - prepared, solver_time=end - prepared,
                                              info={"iterations": float(b.ints[ws.I_ITERATIONS])})
            return estimate
        self._hand_over_wrist()  # the per-call step takes this step from its start, from the last wrist pose
        return None

    def _hand_over_wrist(self) -> None:
        """The last wrist pose from the whole step's buffers to the per-call step's ``_previous_wrist``."""
        if self._wrist_in_buffers and self._whole is not None:
            f = self._whole.floats
            self._previous_wrist = None if not f[ws.F_HAS_PREV] else (
                f[ws.F_PREV_POS:ws.F_PREV_POS + 3].copy(), f[ws.F_PREV_ROT:ws.F_PREV_ROT + 9].reshape(3, 3).copy())
        self._wrist_in_buffers = False

    def _check_daqp_call(self, b: ws.WholeStepBuffers, z: Array, flag: int) -> None:
        """The kernel's own DAQP call (:func:`agents.qp.whole_step.solve_daqp`) against ``daqp.solve``'s z and flag
        on the same problem: bit for bit, or it warns and DAQP is called from Python from now on."""
        got = ws.solve_daqp(b.floats, b.ints)
        self._daqp_in_kernel = bool(got == flag and np.array_equal(b.solution(), z))
        if not self._daqp_in_kernel:
            warnings.warn(f"DAQP called from the whole step's kernel disagrees with daqp.solve (flag {got} against "
                          f"{flag}): daqp.solve is called from now on", stacklevel=4)

    def _whole_estimate(self, f: Array, elapsed: float) -> Estimate:
        """The whole step's estimate, kept as :meth:`estimate` keeps it, for :meth:`plan` (the first control
        problem infeasible, or not condensed): the state, the wrist pose, the estimate's objects."""
        est, cfg = self.estimator, self.estimator.config
        scalars = f[ws.F_STEP + condensed.STEP_SCALARS:ws.F_STEP + condensed.STEP_X]
        est.angle, est.contact_offset = float(scalars[0]), float(scalars[1])
        f[ws.F_PREV_POS:ws.F_PREV_POS + 12] = f[ws.F_POS:ws.F_POS + 12]
        f[ws.F_HAS_PREV] = 1.0
        self.one_call_steps += 1
        x = f[ws.F_STEP + condensed.STEP_X:ws.F_STEP + condensed.STEP_SIZE].copy()
        result = QPResult(values={"v": x[:12], "offset_rate": x[12:13].reshape(())}, status="optimal", ok=True,
                          backend="condensed", solve_time=elapsed, solver_time=elapsed, objective=float(x[13]))
        final = f[ws.F_FINAL:ws.F_FINAL + k.STATE_SIZE + 6].copy()
        s = BlockState(est.angle, final[k.R_O:k.R_O + 9].reshape(3, 3), final[k.P_O:k.P_O + 3],
                       final[k.R_C:k.R_C + 9].reshape(3, 3), final[k.P_C:k.P_C + 3],
                       final[k.R_W:k.R_W + 9].reshape(3, 3), final[k.P_W:k.P_W + 3], final[k.P_RE:k.P_RE + 3],
                       final[k.EDGES:k.EDGES + 6].reshape(2, 3), final[k.X_AT:k.X_AT + 6],
                       float(est.contact_offset))
        LG = f[ws.F_LG:ws.F_LG + 108].reshape(3, 6, 6).copy()
        slope = f[ws.F_SLOPE:ws.F_SLOPE + 36].reshape(6, 6).copy()
        local = LocalCupModel(f[ws.F_XLIN:ws.F_XLIN + 6].copy(), slope, LG[2], LG[0], LG[1], cfg.slope)
        estimate = Estimate(est.angle, s, final[k.STATE_SIZE:], f[ws.F_XM:ws.F_XM + 6].copy(), local, result)
        self._last = (estimate, final, LG[0], slope)
        return estimate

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
        self._first_result = None
        if self._wrist_in_buffers:  # the last step was a whole one
            self._hand_over_wrist()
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
        first, self._first_result = self._first_result, None
        if first is not None:  # the whole step wrote every parameter and found the first problem infeasible
            f = self._whole.floats
            return ctl.solve_plan(s, float(f[ws.F_GOAL]), float(f[ws.F_THRESHOLD]), cfg.backend, cfg.fallback,
                                  first=first)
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
        if ctl.stiffness_scale != 1.0:  # eq. 14's slope times the learnt stiffness (TiltController.set_parameters)
            at = self._ctl_at[3]
            ctl.qp.parameter_vector[at:at + 72] *= ctl.stiffness_scale
        if self._ctl_params:
            ctl.qp.mark_assigned(self._ctl_params)
            self._ctl_params = []
        return ctl.solve_plan(s, goal, threshold, cfg.backend, cfg.fallback)
