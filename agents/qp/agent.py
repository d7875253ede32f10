"""The paper's QP agent: cup model + state estimation (Sec. 5) + robust control (Sec. 6).

The agent knows the nominal task (``env.unwrapped.task``), a calibration data set of
its cup (Sec. 7.2), which it is handed (``calibration=``) or, by default, gets from
:func:`suction_gym.calibration.calibration_for_task` for the task's preset (collected on
the simulated rig on first use and cached on disk), and the observations, nothing of
the simulator. Per step it estimates the block's tilt from the wrist pose and the F/T
wrench (:mod:`agents.qp.estimator`), plans the wrist's twist and the contact forces
towards the reference (:mod:`agents.qp.controller`) and returns the twist as a unit
action. A failed control QP returns the hold action (zeros), says so in ``info`` and
is counted.

One :meth:`QPAgent.act` serves both effectors; what differs is an :class:`~agents.qp.effector.EffectorQP`
strategy: :class:`SuctionCupQP` (the cup model, the seal's bounds) or, with a point
finger on the wrist (``task.effector == "point_finger"``, config
``agents/presets/qp_point_finger.yaml``), :class:`~agents.qp.point_finger.PointFingerQP`
(the finger's contact geometry and unilateral contact instead of the seal; no cup
model, no calibration).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.qp import step_kernels, whole_step
from agents.qp.config import QPAgentConfig, load_agent_config
from agents.qp.controller import ControlPlan, TiltController
from agents.qp.cup_model import LocallyLinearCupModel
from agents.qp.effector import EffectorQP
from agents.qp.estimator import Estimate, TiltEstimator
from agents.qp.fused_step import FusedCupStep
from agents.qp.fused_step import supports as fused_supports
from agents.qp.kinematics import BlockTiltKinematics
from agents.qp.local_model import linearise
from agents.qp.point_finger import PointFingerQP
from agents.qp.statics import liftable
from suction_gym.calibration import calibration_for_task
from suction_gym.calibration.dataset import CalibrationDataset, load_calibration
from suction_gym.config import ConfigError
from suction_gym.mechanics.rotations import quat_to_matrix
from suction_gym.spaces import OBS_SLICES, OBSERVATION_SIZE
from suction_gym.tasks import Task, available_tasks

Array = NDArray[np.float64]
#: What the agent does when the tilt's control QP is infeasible, counted per episode in ``info["degradations"]``:
#: the flat block's QP, a relaxed normal-force threshold, a shorter tilt step, a widened displacement bound,
#: softened edge cones, the hold; and once per episode, at its start, the cones at the told friction without
#: the margin (``controller.drop_unliftable_margin``)
#: (see :meth:`agents.qp.controller.TiltController.plan`).
DEGRADATIONS = ("preload", "threshold", "step", "trust", "soft_cone", "hold", "cone_margin")
#: What ``calibration=`` accepts: a data set, a data-set file (``.npz``, or the real rig's JSON layout), or
#: overrides of the config's ``calibration``.
CalibrationSource = CalibrationDataset | str | Path | Mapping[str, Any] | None


#: whether this process has compiled the step's kernels (:meth:`QPAgent.warm_up`)
_KERNELS_WARM = False
#: a whole step's ``info`` (:meth:`QPAgent._whole_act`): every key in act()'s order, with the values every whole step
#: shares (its first control problem solved by DAQP, its estimate condensed, no degradation); None where each step
#: writes its own
_WHOLE_INFO: dict[str, Any] = {
    "estimated_angle": None, "estimated_object_rotation": None, "estimated_object_position": None,
    "planned_forces": None, "planned_velocity": None, "goal": None, "normal_threshold": None,
    "controller_status": "optimal", "controller_backend": "daqp", "hold": False, "tared": None, "failures": None,
    "degradation": "none", "degradations": None,
    "estimated_contact_offset": None, "start_offset": None, "table_offset": None, "stiffness_scale": None,
    "estimated_displacement": None, "measured_displacement": None, "contact_wrench": None,
    "estimator_status": "optimal", "estimator_backend": "condensed", "estimator_solve_time": None, "friction": None,
    "cone_violation": 0.0, "crosscheck_gap": None,
    "estimate_time": None, "control_time": None, "controller_solve_time": None, "act_time": None,
}

def task_preset(task: Task) -> str:
    """The preset whose cup the task's calibration comes from (a task that is no preset: ``"light"``'s cup)."""
    return task.name if task.name in available_tasks() else "light"


def calibration_dataset(config: QPAgentConfig, preset: str = "light") -> CalibrationDataset:
    """The calibration data a QP agent config names: its ``dataset`` file, or the rig's for ``preset``.

    The rig's run comes from :func:`suction_gym.calibration.calibration_for_task`
    (cached on disk, keyed on the rig's fingerprint, the sample count and the seed).
    """
    cal = config.calibration
    if cal.dataset is not None:
        return load_calibration(cal.dataset)
    return calibration_for_task(preset, n_samples=cal.n_samples, seed=cal.seed, rig=cal.rig,
                                cache_dir=cal.cache_dir, progress=cal.progress)


def split_calibration(calibration: CalibrationSource) -> tuple[CalibrationDataset | None, dict[str, Any]]:
    """``calibration=`` as (a given data set or None, overrides of the config's ``calibration`` section)."""
    if calibration is None:
        return None, {}
    if isinstance(calibration, CalibrationDataset):
        return calibration, {}
    if isinstance(calibration, Mapping):
        return None, dict(calibration)
    if isinstance(calibration, (str, Path)):
        path = Path(calibration)
        if not path.is_file():
            raise FileNotFoundError(f"calibration data set {str(path)!r} does not exist")
        return load_calibration(path), {}
    raise TypeError(f"calibration must be a CalibrationDataset, a path or a mapping of settings, "
                    f"got {type(calibration).__name__}")


def table_share(offset: float, table_range: tuple[float, float], pad_range: tuple[float, float],
                lean: float = 0.0) -> float:
    """The table's share of the block top's height ``offset`` over the believed one (m).

    The start measures table plus pad: the table is believed where it was unless that
    cannot be: the table nearest the believed one (0) within ``table_range`` that a pad
    within ``pad_range`` completes to ``offset``, or the nearest end of ``table_range``
    when none does. A top below the believed one lowers the table (a pad cannot); one
    above it raises the table only beyond the thickest pad, and ``lean`` of the way
    (0-1) from that table to the highest one a pad completes (``EstimatorConfig.table_lean``).
    """
    low = max(table_range[0], offset - pad_range[1])
    high = min(table_range[1], offset - pad_range[0])
    if low > high:
        return table_range[1] if offset - pad_range[1] > table_range[1] else table_range[0]
    nearest = min(max(0.0, low), high)
    if lean and high > nearest:
        return nearest + lean * (high - nearest)
    return nearest


class SuctionCupQP(EffectorQP):
    """The paper's agent with the suction cup: cup-model estimator (Sec. 5) and the seal's control QP (Sec. 6)."""

    def __init__(self, kinematics: BlockTiltKinematics, task: Task, config: QPAgentConfig,
                 model: LocallyLinearCupModel) -> None:
        self.config = config
        self.model = model
        self.estimator = TiltEstimator(kinematics, config.estimator)
        self.controller = TiltController(kinematics, task, config.controller)
        #: the cones at the told friction, no margin: the block is not liftable within it (drop_unliftable_margin)
        self.margin_dropped = False
        self._margin_key: tuple[Any, ...] | None = None  # what the margin was decided on: the cup's data, the task
        #: the step on the compiled kernels (agents.qp.fused_step), or None: the numpy path
        self.fused: FusedCupStep | None = None
        if config.kernels == "compiled" and not step_kernels.COMPILED:
            raise ConfigError("qp agent kernels 'compiled' needs numba, which is not installed (pip install numba)")
        if config.kernels == "compiled" and not fused_supports(config):
            raise ConfigError("qp agent kernels 'compiled' does not cover estimator.inverse 'newton' (use 'auto')")
        if config.kernels != "numpy" and step_kernels.COMPILED and fused_supports(config):
            self.fused = FusedCupStep(self.estimator, self.controller, model, config)
        self.start_offset: float | None = None  # the block top's height over the believed one at the start, m
        self._rest_angle = math.radians(config.estimator.rest_angle_deg)
        self._resting = False  # the rest's estimate (preload_stiffness) still taken: the block not yet lifted
        self._rest: tuple[Array, Array] | None = None  # the last reading's (X, W) on the flat block
        self._stiffness_sums = [0.0, 0.0, 0]  # sums of predicted . measured and predicted^2, the count
        self._held_flat = False  # the last plan was the flat block's (preload): the block held still since
        self._rest_offset: float | None = None  # the lip's offset the rest's readings are taken at, m

    def _unliftable_within_margin(self, task: Task) -> bool:
        """Whether the believed block lifts off within the seal's planning limits only with a push beyond the
        cup's calibration data at the margin's cones, but within it at the told friction's."""
        ctl = self.controller
        if ctl.margin_friction >= ctl.told_friction:
            return False
        reserve = self.config.controller.seal_margin
        max_push = self.model.max_push
        within_margin = liftable(task, ctl.margin_friction, reserve, max_push)
        return not within_margin and liftable(task, ctl.told_friction, reserve, max_push)

    def reset(self, task: Task) -> None:
        key = (self.model.max_push, id(task), task.name, task.finger_offset)
        if self.config.controller.drop_unliftable_margin and self._margin_key != key:
            self._margin_key = key
            self.margin_dropped = self._unliftable_within_margin(task)
        ctl = self.controller
        ctl.friction = ctl.told_friction if self.margin_dropped else ctl.margin_friction
        self.estimator.reset(0.0)
        self.controller.reset(quat_to_matrix(task.initial_wrist_quat))
        if self.fused is not None:
            self.fused.model = self.model
            self.fused.reset()
        self.start_offset = None
        self._resting = self.config.estimator.preload_stiffness
        self._rest, self._stiffness_sums, self._held_flat, self._rest_offset = None, [0.0, 0.0, 0], False, None
        self.controller.stiffness_scale = 1.0

    def estimate(self, wrist_position: Array, wrist_rotation: Array, reading: Array) -> Estimate:
        cfg = self.config
        if self.start_offset is None and cfg.estimator.start_height != "none":
            self._believe_start_height(wrist_position, wrist_rotation, reading)
        wrist_position = self.estimator.believed_wrist(wrist_position)  # a table believed off: seen from the nominal
        if self._resting:
            self._learn_at_rest(wrist_position, wrist_rotation, reading)
        if self.fused is not None:
            estimate = self.fused.estimate(wrist_position, wrist_rotation, reading)
        else:
            estimate = self.estimator.update(wrist_position, wrist_rotation, reading, self.model, cfg.backend,
                                             cfg.fallback)
        if self._resting and estimate.angle >= self._rest_angle:
            self._resting = False  # lifted: the cup's displacement no longer follows from the wrist alone
        return estimate

    def _learn_at_rest(self, wrist_position: Array, wrist_rotation: Array, reading: Array) -> None:
        """While the block rests: the cup's stiffness over the model's (``estimator.preload_stiffness``).

        Over the steps whose plan was the flat block's, the block held still, so the cup's
        displacement change is the wrist's alone: the measured change of the bending torques
        against the model's slope times that change gives one scale (least squares), which
        eq. 14 uses from then on (:attr:`TiltController.stiffness_scale`).
        """
        cfg = self.config.estimator
        if self._rest_offset is None:  # the lip where the start believes it (start_height), for the whole rest
            self._rest_offset = self.estimator.contact_offset
        X, W = self.estimator.rest_reading(wrist_position, wrist_rotation, reading, self._rest_offset)
        if self._rest is not None and self._held_flat:
            # the block held still since the last reading: the cup's change is the wrist's alone
            X_last, W_last = self._rest
            slope = self.model.jacobian(X_last) if cfg.slope == "jacobian" else self.model.stiffness(X_last)
            predicted = (slope @ (X - X_last))[3:5]  # the bending torques: what the tilt's plans change
            measured = (W - W_last)[3:5]
            sums = self._stiffness_sums
            sums[0] += float(predicted @ measured)
            sums[1] += float(predicted @ predicted)
            sums[2] += 1
            if sums[2] >= cfg.stiffness_min_steps and sums[1] > 0.0:
                low, high = cfg.stiffness_range
                self.controller.stiffness_scale = min(max(sums[0] / sums[1], low), high)
        self._rest = (X, W)

    def whole_step(self, obs: Array, tare: Array, action_scale: Array) -> tuple[Any, ...] | Estimate | None:
        """The compiled step from the observation to the action in two kernels (:mod:`agents.qp.whole_step`); or
        the estimate, for :meth:`plan` (the first control problem infeasible: the retries); or None: this step
        takes :meth:`estimate` and :meth:`plan` (the start's height still to believe, a degenerate problem...)."""
        if self.fused is None or (self.start_offset is None and self.config.estimator.start_height != "none"):
            return None
        if self._resting:
            return None  # the rest's readings (preload_stiffness) are the per-call step's
        return self.fused.whole_step(obs, tare, action_scale)

    def whole_report(self, info: dict[str, Any], final: Array, measured: Array, solve_time: float) -> None:
        """:meth:`report`'s entries of a whole step (its estimate solved condensed, its plan the first problem's),
        written into ``info`` (a copy of :data:`_WHOLE_INFO`, whose key order they keep): cheaper than a new dict
        merged into act()'s."""
        info["estimated_contact_offset"] = self.estimator.contact_offset
        info["start_offset"] = self.start_offset
        info["table_offset"] = self.estimator.table_offset
        info["stiffness_scale"] = self.controller.stiffness_scale
        info["estimated_displacement"] = final[step_kernels.X_AT:step_kernels.STATE_SIZE]
        info["measured_displacement"] = measured
        info["contact_wrench"] = final[step_kernels.STATE_SIZE:]
        info["estimator_solve_time"] = solve_time
        info["friction"] = self.controller.friction

    def _believe_start_height(self, wrist_position: Array, wrist_rotation: Array, reading: Array) -> None:
        """At the first observation: where the block's top is, from the wrist's pose and the F/T (the rig's own)."""
        offset = self.estimator.start_offset(wrist_position, wrist_rotation, reading, self.model)
        self.start_offset = offset
        cfg = self.config.estimator
        if cfg.start_height == "table":
            table = table_share(offset, cfg.table_range, cfg.pad_range, cfg.table_lean)
            # within the start's resolution the believed table stands; a pad is left to the estimated contact offset
            self.estimator.table_offset = table if abs(table) > cfg.start_resolution else 0.0
        else:  # "contact": all of it the lip's offset, where the estimated contact offset starts
            limit = cfg.max_contact_offset
            self.estimator.contact_offset = min(max(offset, -limit), limit)

    def plan(self, estimate: Estimate, reference: float) -> ControlPlan:
        """The control QP's plan (compiled or numpy); while the block rests, remembers whether it held it flat."""
        plan = self._plan(estimate, reference)
        if self._resting:
            self._held_flat = plan.degradation == "preload"
        return plan

    def _plan(self, estimate: Estimate, reference: float) -> ControlPlan:
        cfg = self.config
        if self.fused is not None:
            return self.fused.plan(estimate, reference)
        local = estimate.local  # "shared": the estimator's linearisation
        if cfg.controller.linearise_at == "estimate":
            local = linearise(self.model, estimate.state.X, cfg.estimator.slope)
        return self.controller.plan(estimate.state, estimate.wrench, local, reference, cfg.backend, cfg.fallback)

    def report(self, estimate: Estimate, plan: ControlPlan) -> dict[str, Any]:
        cfg = self.config
        gap = None
        if cfg.crosscheck and plan.velocity is not None and cfg.fallback is not None:
            check = self.controller.qp.solve(cfg.fallback)  # same parameters, another backend
            gap = float("inf") if not check.ok else float(max(
                np.max(np.abs(check.values["v"] - plan.velocity)),
                np.max(np.abs(check.values["lambda"] - plan.forces))))
        est = estimate.result
        return {
            "estimated_contact_offset": estimate.state.contact_offset,
            "start_offset": self.start_offset,
            "table_offset": self.estimator.table_offset,
            "stiffness_scale": self.controller.stiffness_scale,
            "estimated_displacement": estimate.state.X,
            "measured_displacement": estimate.measured_displacement,
            "contact_wrench": estimate.wrench,
            "estimator_status": est.status if est is not None else "skipped",
            "estimator_backend": est.backend if est is not None else None,
            "estimator_solve_time": est.solve_time if est is not None else 0.0,
            "friction": plan.friction,
            "cone_violation": plan.cone_violation,
            "crosscheck_gap": gap,
        }


class QPAgent:
    """The paper's estimation-control agent (see the module docstring).

    Args:
        config: a :class:`QPAgentConfig`, a YAML path, a preset name (a string without a
            YAML suffix) or a mapping, or None for the ``qp`` preset (``agents/presets/qp.yaml``).
        calibration: the cup's calibration data: a
            :class:`~suction_gym.calibration.dataset.CalibrationDataset` or its file
            (``.npz``); or a mapping, taken as overrides of the config's ``calibration``
            section (e.g. ``{"progress": False}``); None: the config's, by default
            :func:`suction_gym.calibration.calibration_for_task` for the env's task
            preset. Unused with the point finger.
        **overrides: nested overrides of the config's fields, e.g.
            ``backend="clarabel"`` or ``controller={"normal_force": 3.0}``.

    After each :meth:`act`, ``info`` holds the estimated angle and pose, the estimated
    cup displacement, the planned contact forces, both QPs' status and solve times, and
    the problem the plan solved: ``goal`` (eq. 1), ``normal_threshold`` (eq. 10),
    ``friction`` (eq. 9), ``cone_violation`` (N), whether the reading was ``tared``, ``degradation`` (``"none"`` or one
    of :data:`DEGRADATIONS`) with the episode's counts in ``degradations``.
    """

    name = "qp"

    def __init__(self, config: QPAgentConfig | str | Path | dict[str, Any] | None = None,
                 calibration: CalibrationSource = None, **overrides: Any) -> None:
        dataset, calibration_overrides = split_calibration(calibration)
        if calibration_overrides:
            overrides["calibration"] = calibration_overrides
        self.config = load_agent_config(config, **overrides)
        self.calibration = dataset
        self.task: Task | None = None
        self.model: LocallyLinearCupModel | None = None
        self.effector = "suction_cup"
        self.effector_qp: EffectorQP | None = None
        self.info: dict[str, Any] = {}
        self.failures = 0
        self.steps = 0
        self.degradations = dict.fromkeys(DEGRADATIONS, 0)
        self._tare = np.zeros(6)
        self.tared = False
        self._model_key: tuple[Any, ...] | None = None
        self._compiled_key: tuple[Any, ...] | None = None
        self._compiled_step = False
        self._action_scale = np.ones(6)

    @property
    def estimator(self) -> Any:
        """The effector's estimator (:class:`~agents.qp.estimator.TiltEstimator` for the cup)."""
        return None if self.effector_qp is None else self.effector_qp.estimator

    @property
    def controller(self) -> Any:
        """The effector's control QP (:class:`~agents.qp.controller.TiltController` for the cup)."""
        return None if self.effector_qp is None else self.effector_qp.controller

    # ------------------------------------------------------------------ episode
    def prepare(self, env: Any) -> None:
        """Compile the QPs and the step's kernels for ``env``'s task now, before ``env.reset()``.

        On a rig ``env.reset()`` approaches, seals and preloads the cup and the F/T and EGM
        streams run from then on: a first compile after it (about 30 s of CPU on an empty
        numba cache, holding the interpreter) starves their threads, and the rig faults
        (``ft_timeout``). :func:`~suction_gym.evaluation.runner.run_episode` calls this
        before the env's reset; ``reset(env)`` after it is then cheap and leaves the agent
        as a plain reset does. Once compiled for this task (a later episode), it does nothing.
        """
        if _KERNELS_WARM and self.effector_qp is not None and self.task is env.unwrapped.task:
            return
        self.reset(env)

    def reset(self, env: Any) -> None:
        """Read the nominal task, load the cup model, compile the QPs (once per task)."""
        task: Task = env.unwrapped.task
        self.task = task
        effector = getattr(task, "effector", "suction_cup")
        if self.config.effector is not None and self.config.effector != effector:
            raise ConfigError(f"this QP agent is configured for effector {self.config.effector!r}, the task has "
                              f"{effector!r}")
        self.effector = effector
        self.failures = 0
        self.steps = 0
        self.info = {}
        self._tare = np.zeros(6)
        self.tared = False
        if self.config.tare == "free_space":
            # the rig operator's bias: the sensor's free-space reading before contact (a measurement, not the truth)
            reading = getattr(env.unwrapped, "free_space_reading", None)
            if reading is not None:
                self._tare = np.asarray(reading, dtype=np.float64).copy()
                self.tared = True
        compiled_key = (effector, id(task), task.name, task.finger_offset, task.tilt_direction, task.target_angle)
        if effector == "suction_cup":
            self._load_model(task)
        if self.effector_qp is None or self._compiled_key != compiled_key:
            kinematics = BlockTiltKinematics(task)
            self.kinematics = kinematics
            if effector == "point_finger":
                self.effector_qp = PointFingerQP(kinematics, task, self.config)
            else:
                assert self.model is not None
                self.effector_qp = SuctionCupQP(kinematics, task, self.config, self.model)
            self._compiled_key = compiled_key
        elif isinstance(self.effector_qp, SuctionCupQP):
            self.effector_qp.model = self.model
        self.effector_qp.reset(task)
        self.degradations = self._episode_degradations()
        # the compiled step's plumbing: the wrist's rotation and the unit action by kernels (as numpy's)
        self._compiled_step = getattr(self.effector_qp, "fused", None) is not None
        self._action_scale = np.asarray(task.action_scale, dtype=np.float64)
        if self._compiled_step and not _KERNELS_WARM:
            self.warm_up()

    def warm_up(self) -> None:
        """Compile the step's kernels now, at the reset, not within the episode (then reset again).

        numba compiles a kernel at its first call: about 30 s of CPU on a fresh install
        (``docs/qp_speed.md``), a few seconds to load the cache later. Done in the first
        episode's first act(), that is a pause between two steps with the wrist still (on
        a rig: the robot holding its set-point) and an act() time far off every other.
        Two act() on the nominal start here compile them (the first checks the condensed QPs
        against the full ones, the second takes the one-call estimation step); the agent is
        then reset as before, so the episode's actions are those of an agent never warmed up.
        """
        global _KERNELS_WARM
        task = self.task
        assert task is not None and self.effector_qp is not None, "call reset(env) before warm_up()"
        obs = np.zeros(OBSERVATION_SIZE)
        obs[OBS_SLICES["wrist_pos"]] = task.initial_wrist_position
        obs[OBS_SLICES["wrist_quat"]] = task.initial_wrist_quat
        tare = self._tare
        for _ in range(2):  # the second act() takes the paths the first one checks (the condensed estimation step)
            self.act(obs)
        self.effector_qp.reset(task)
        self.failures, self.steps, self.info, self._tare = 0, 0, {}, tare
        self.degradations = self._episode_degradations()
        _KERNELS_WARM = True

    def _episode_degradations(self) -> dict[str, int]:
        """The episode's counts at its start: none, but ``cone_margin`` 1 when its cones go without the margin."""
        counts = dict.fromkeys(DEGRADATIONS, 0)
        counts["cone_margin"] = int(getattr(self.effector_qp, "margin_dropped", False))
        return counts

    def _load_model(self, task: Task) -> None:
        """The cup model from the given calibration data, or the config's (once per data set)."""
        if self.calibration is not None:
            model_key: tuple[Any, ...] = ("given", id(self.calibration), repr(self.config.model))
        else:
            model_key = (task_preset(task), repr(self.config.calibration), repr(self.config.model))
        if self.model is None or self._model_key != model_key:
            dataset = self.calibration
            if dataset is None:
                dataset = calibration_dataset(self.config, task_preset(task))
            self.model = LocallyLinearCupModel.from_dataset(
                dataset, method=self.config.model.method, **self.config.model.options)
            self._model_key = model_key

    # ------------------------------------------------------------------ control
    def act(self, obs: NDArray[np.floating]) -> NDArray[np.float32]:
        """The unit wrist twist for this step (zeros when the control QP fails)."""
        effector_qp = self.effector_qp
        assert self.task is not None and effector_qp is not None, "call reset(env) before act()"
        start = time.perf_counter()
        obs = np.asarray(obs, dtype=np.float64)
        estimate = None
        if self._compiled_step:
            whole = effector_qp.whole_step(obs, self._tare, self._action_scale)
            if isinstance(whole, tuple):
                return self._whole_act(whole, start)
            estimate = whole  # estimated, the plan's retries to follow; None: the step below from its start
        wrist_position = obs[OBS_SLICES["wrist_pos"]]
        if self._compiled_step:
            wrist_rotation = np.empty((3, 3))
            step_kernels.quat_to_matrix(obs[OBS_SLICES["wrist_quat"]], wrist_rotation)
        else:
            wrist_rotation = quat_to_matrix(obs[OBS_SLICES["wrist_quat"]])
        reading = obs[OBS_SLICES["wrench"]] - self._tare
        reference = float(obs[OBS_SLICES["reference"]][0])
        if estimate is None:
            estimate = effector_qp.estimate(wrist_position, wrist_rotation, reading)
        t_estimate = time.perf_counter()
        plan = effector_qp.plan(estimate, reference)
        if plan.velocity is None:
            action = np.zeros(6, dtype=np.float32)  # the safe hold
            self.failures += 1
        elif self._compiled_step:
            action = np.empty(6, dtype=np.float32)
            step_kernels.unit_action(plan.velocity, self._action_scale, action)
        else:
            action = np.clip(plan.velocity[6:12] / np.asarray(self.task.action_scale), -1.0, 1.0).astype(np.float32)
        end = time.perf_counter()
        self.steps += 1
        degradation = getattr(plan, "degradation", "hold" if plan.velocity is None else "none")
        if degradation != "none":
            self.degradations[degradation] += 1
        self.info = {
            "estimated_angle": estimate.angle,
            "estimated_object_rotation": estimate.state.object_rotation,
            "estimated_object_position": estimate.state.object_position,
            "planned_forces": plan.forces,
            "planned_velocity": plan.velocity,
            "goal": plan.goal,
            "normal_threshold": plan.normal_force,
            "controller_status": plan.result.status,
            "controller_backend": plan.result.backend,
            "hold": plan.velocity is None,
            "tared": self.tared,
            "failures": self.failures,
            "degradation": degradation,
            "degradations": dict(self.degradations),
            **effector_qp.report(estimate, plan),
            "estimate_time": t_estimate - start,
            "control_time": end - t_estimate,
            "controller_solve_time": plan.result.solve_time,
            "act_time": end - start,
        }
        return action


    def _whole_act(self, whole: tuple[Any, ...], start: float) -> NDArray[np.float32]:
        """act()'s bookkeeping and ``info`` after a whole step (:meth:`SuctionCupQP.whole_step`): as :meth:`act`'s.

        ``info`` is a copy of :data:`_WHOLE_INFO` (the entries every whole step shares, the keys in their order)
        with this step's entries written in: a dict literal of 30 entries and a merged one cost several times that.
        """
        action, out, goal, threshold, prepare_time, solve_time = whole
        end = time.perf_counter()
        self.steps += 1
        effector_qp = self.effector_qp
        assert isinstance(effector_qp, SuctionCupQP)
        final = out[whole_step.OUT_FINAL:whole_step.OUT_XM]
        info = _WHOLE_INFO.copy()
        info["estimated_angle"] = effector_qp.estimator.angle
        info["estimated_object_rotation"] = final[step_kernels.R_O:step_kernels.R_O + 9].reshape(3, 3)
        info["estimated_object_position"] = final[step_kernels.P_O:step_kernels.P_O + 3]
        info["planned_forces"] = out[12:24]
        info["planned_velocity"] = out[:12]
        info["goal"] = goal
        info["normal_threshold"] = threshold
        info["tared"] = self.tared
        info["failures"] = self.failures
        info["degradations"] = dict(self.degradations)
        effector_qp.whole_report(info, final, out[whole_step.OUT_XM:whole_step.OUT_XM + 6], prepare_time)
        info["estimate_time"] = prepare_time
        info["control_time"] = end - start - prepare_time
        info["controller_solve_time"] = solve_time
        info["act_time"] = end - start
        self.info = info
        return action


def make_agent(model: str | None = None, **kwargs: Any) -> QPAgent:
    """Registry factory ``qp``: ``model`` is an optional agent config YAML or preset (default: the ``qp`` preset)."""
    return QPAgent(model, **kwargs)


def make_point_finger_agent(model: str | None = None, **kwargs: Any) -> QPAgent:
    """Registry factory ``qp_point_finger``: the ``qp_point_finger`` preset unless ``model`` names another."""
    return QPAgent(model or "qp_point_finger", **kwargs)


def make_keep_orientation_agent(model: str | None = None, **kwargs: Any) -> QPAgent:
    """Registry factory ``qp_keep_orientation``: a strong C_rot towards the start (large cup bends)."""
    return QPAgent(model or "qp_keep_orientation", **kwargs)


def make_robust_agent(model: str | None = None, **kwargs: Any) -> QPAgent:
    """Registry factory ``qp_robust``: the paper's agent with the low-friction switches (the ``qp_robust`` preset)."""
    return QPAgent(model or "qp_robust", **kwargs)
