"""The paper's QP agent: cup model + state estimation (Sec. 5) + robust control (Sec. 6).

The agent knows the nominal task (``env.unwrapped.task``), a calibration data set of
its cup from the calibration rig (Sec. 7.2; collected on first use and cached on disk)
and the observations, nothing of the simulator. Per step it estimates the block's
tilt from the wrist pose and the F/T wrench (:mod:`agents.qp.estimator`), plans the
wrist's twist and the contact forces towards the reference
(:mod:`agents.qp.controller`) and returns the twist as a unit action. A failed control
QP returns the hold action (zeros), says so in ``info`` and is counted.

With a point finger on the wrist (``task.effector == "point_finger"``, config
``configs/agents/qp_point_finger.yaml``) the same agent estimates from the finger's
contact geometry and controls with the finger's unilateral contact instead of the seal
(:mod:`agents.qp.point_finger`); it needs no cup model then.
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.qp.config import QPAgentConfig, load_agent_config
from agents.qp.controller import TiltController
from agents.qp.cup_model import LocallyLinearCupModel
from agents.qp.estimator import TiltEstimator
from agents.qp.kinematics import BlockTiltKinematics, quat_to_matrix
from agents.qp.local_model import linearise
from agents.qp.point_finger import PointFingerController, PointFingerEstimator
from suction_gym.calibration.dataset import CalibrationDataset
from suction_gym.config import CONFIG_DIR, ConfigError
from suction_gym.spaces import OBS_SLICES
from suction_gym.tasks import Task, available_tasks

#: Environment variable that moves the calibration cache.
CACHE_ENV_VAR = "SUCTION_GYM_CACHE"


def default_cache_dir() -> Path:
    """``$SUCTION_GYM_CACHE`` or ``~/.cache/suction_gym``."""
    root = os.environ.get(CACHE_ENV_VAR)
    return Path(root) if root else Path.home() / ".cache" / "suction_gym"


def calibration_dataset(config: QPAgentConfig, preset: str = "light") -> CalibrationDataset:
    """The agent's calibration data: the configured file, or the rig's run (cached on disk).

    The cache file is keyed by the rig's fingerprint (its model, cup law and settings),
    the sample count and the seed, so a changed cup law or rig collects afresh.
    """
    cal = config.calibration
    if cal.dataset is not None:
        return CalibrationDataset.load(cal.dataset)
    from suction_gym.calibration.rig import CalibrationRig, RigConfig
    from suction_gym.config import from_dict

    rig_config = from_dict(RigConfig, {**cal.rig, "n_samples": cal.n_samples, "seed": cal.seed},
                           where="qp agent calibration.rig")
    rig = CalibrationRig(preset, config=rig_config)
    folder = Path(cal.cache_dir) if cal.cache_dir else default_cache_dir()
    path = folder / "calibration" / f"rig_{preset}_{rig.fingerprint()}_n{cal.n_samples}_s{cal.seed}.npz"
    if path.is_file():
        return CalibrationDataset.load(path)
    dataset = rig.collect(progress=cal.progress)
    dataset.save(path)
    return dataset


class QPAgent:
    """The paper's estimation-control agent (see the module docstring).

    Args:
        config: a :class:`QPAgentConfig`, a YAML path or mapping, or None for
            ``configs/agents/qp.yaml``.
        **overrides: nested overrides of the config's fields, e.g.
            ``backend="clarabel"`` or ``controller={"normal_force": 3.0}``.

    After each :meth:`act`, ``info`` holds the estimated angle and pose, the estimated
    cup displacement, the planned contact forces, both QPs' status and solve times.
    """

    name = "qp"

    def __init__(self, config: QPAgentConfig | str | Path | dict[str, Any] | None = None, **overrides: Any) -> None:
        self.config = load_agent_config(config, **overrides)
        self.task: Task | None = None
        self.model: LocallyLinearCupModel | None = None
        self.estimator: TiltEstimator | None = None
        self.controller: TiltController | None = None
        self.info: dict[str, Any] = {}
        self.failures = 0
        self.steps = 0
        self._model_key: tuple[Any, ...] | None = None
        self._compiled_key: tuple[Any, ...] | None = None
        self.effector = "suction_cup"
        self.finger_estimator: PointFingerEstimator | None = None
        self.finger_controller: PointFingerController | None = None

    # ------------------------------------------------------------------ episode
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
        if effector == "point_finger":
            self._reset_point_finger(task)
            return
        preset = task.name if task.name in available_tasks() else "light"
        model_key = (preset, dataclasses.astuple(self.config.calibration), repr(self.config.model))
        if self.model is None or self._model_key != model_key:
            dataset = calibration_dataset(self.config, preset)
            self.model = LocallyLinearCupModel.from_dataset(
                dataset, method=self.config.model.method, **self.config.model.options)
            self._model_key = model_key
        compiled_key = (id(task), task.name, task.finger_offset, task.tilt_direction, task.target_angle)
        if self.estimator is None or self.controller is None or self._compiled_key != compiled_key:
            self.kinematics = BlockTiltKinematics(task)
            self.estimator = TiltEstimator(self.kinematics, self.config.estimator)
            self.controller = TiltController(self.kinematics, task, self.config.controller)
            self._compiled_key = compiled_key
        self.estimator.reset(0.0)
        self.controller.reset(quat_to_matrix(task.initial_wrist_quat))

    def _reset_point_finger(self, task: Task) -> None:
        """The point finger's estimator and controller (compiled once per task); no cup model."""
        key = ("point_finger", id(task), task.name, task.finger_offset, task.tilt_direction, task.target_angle)
        if self.finger_controller is None or self._compiled_key != key:
            self.kinematics = BlockTiltKinematics(task)
            self.finger_estimator = PointFingerEstimator(self.kinematics, task, self.config.point_finger)
            self.finger_controller = PointFingerController(self.kinematics, task, self.config.controller,
                                                           self.config.point_finger)
            self._compiled_key = key
        self.finger_estimator.reset(0.0, task.finger_offset)
        self.finger_controller.reset(quat_to_matrix(task.initial_wrist_quat))

    # ------------------------------------------------------------------ control
    def act(self, obs: NDArray[np.floating]) -> NDArray[np.float32]:
        """The unit wrist twist for this step (zeros when the control QP fails)."""
        if self.effector == "point_finger":
            return self._act_point_finger(obs)
        assert self.task is not None and self.estimator is not None and self.controller is not None, \
            "call reset(env) before act()"
        start = time.perf_counter()
        obs = np.asarray(obs, dtype=np.float64)
        cfg = self.config
        wrist_position = obs[OBS_SLICES["wrist_pos"]]
        wrist_rotation = quat_to_matrix(obs[OBS_SLICES["wrist_quat"]])
        reading = obs[OBS_SLICES["wrench"]]
        reference = float(obs[OBS_SLICES["reference"]][0])
        estimate = self.estimator.update(wrist_position, wrist_rotation, reading, self.model,
                                         cfg.backend, cfg.fallback)
        t_estimate = time.perf_counter()
        local = estimate.local  # "shared": the estimator's linearisation
        if cfg.controller.linearise_at == "estimate":
            local = linearise(self.model, estimate.state.X, cfg.estimator.slope)
        plan = self.controller.plan(estimate.state, estimate.wrench, local, reference, cfg.backend, cfg.fallback)
        if plan.velocity is None:
            action = np.zeros(6, dtype=np.float32)  # the safe hold
            self.failures += 1
        else:
            scale = np.asarray(self.task.action_scale)
            action = np.clip(plan.velocity[6:12] / scale, -1.0, 1.0).astype(np.float32)
        end = time.perf_counter()
        gap = None
        if cfg.crosscheck and plan.velocity is not None and cfg.fallback is not None:
            check = self.controller.qp.solve(cfg.fallback)  # same parameters, another backend
            gap = float("inf") if not check.ok else float(max(
                np.max(np.abs(check.values["v"] - plan.velocity)),
                np.max(np.abs(check.values["lambda"] - plan.forces))))
        self.steps += 1
        est = estimate.result
        self.info = {
            "estimated_angle": estimate.angle,
            "estimated_object_rotation": estimate.state.object_rotation,
            "estimated_object_position": estimate.state.object_position,
            "estimated_contact_offset": estimate.state.contact_offset,
            "estimated_displacement": estimate.state.X,
            "measured_displacement": estimate.measured_displacement,
            "contact_wrench": estimate.wrench,
            "planned_forces": plan.forces,
            "planned_velocity": plan.velocity,
            "goal": plan.goal,
            "normal_threshold": plan.normal_force,
            "estimator_status": est.status if est is not None else "skipped",
            "estimator_backend": est.backend if est is not None else None,
            "controller_status": plan.result.status,
            "controller_backend": plan.result.backend,
            "hold": plan.velocity is None,
            "friction_relaxed": self.controller.relaxed,
            "failures": self.failures,
            "estimate_time": t_estimate - start,
            "control_time": end - t_estimate,
            "estimator_solve_time": est.solve_time if est is not None else 0.0,
            "controller_solve_time": plan.result.solve_time,
            "act_time": end - start,
            "crosscheck_gap": gap,
        }
        return action


    def _act_point_finger(self, obs: NDArray[np.floating]) -> NDArray[np.float32]:
        """:meth:`act` with the point finger (:mod:`agents.qp.point_finger`)."""
        assert self.task is not None and self.finger_controller is not None, "call reset(env) before act()"
        start = time.perf_counter()
        obs = np.asarray(obs, dtype=np.float64)
        cfg = self.config
        wrist_position = obs[OBS_SLICES["wrist_pos"]]
        wrist_rotation = quat_to_matrix(obs[OBS_SLICES["wrist_quat"]])
        reference = float(obs[OBS_SLICES["reference"]][0])
        estimate = self.finger_estimator.update(wrist_position, wrist_rotation, obs[OBS_SLICES["wrench"]])
        t_estimate = time.perf_counter()
        plan = self.finger_controller.plan(estimate.state, estimate.force, reference, cfg.backend, cfg.fallback)
        if plan.velocity is None:
            action = np.zeros(6, dtype=np.float32)  # the safe hold
            self.failures += 1
        else:
            action = np.clip(plan.velocity[6:12] / np.asarray(self.task.action_scale), -1.0, 1.0).astype(np.float32)
        end = time.perf_counter()
        self.steps += 1
        self.info = {
            "estimated_angle": estimate.angle,
            "estimated_object_rotation": estimate.state.object_rotation,
            "estimated_object_position": estimate.state.object_position,
            "estimated_contact_offset": estimate.contact_offset,
            "in_contact": estimate.in_contact,
            "contact_wrench": estimate.force,
            "planned_forces": plan.forces,
            "planned_finger_force": None if plan.forces is None else plan.forces[6:9],
            "planned_velocity": plan.velocity,
            "goal": plan.goal,
            "normal_threshold": plan.normal_force,
            "estimator_status": "geometric",
            "controller_status": plan.result.status,
            "controller_backend": plan.result.backend,
            "hold": plan.velocity is None,
            "failures": self.failures,
            "estimate_time": t_estimate - start,
            "control_time": end - t_estimate,
            "controller_solve_time": plan.result.solve_time,
            "act_time": end - start,
        }
        return action


def make_agent(model: str | None = None) -> QPAgent:
    """Factory for ``agents.registry``: ``model`` is an optional agent config YAML (``configs/agents/qp.yaml``)."""
    return QPAgent(model)


def make_point_finger_agent(model: str | None = None) -> QPAgent:
    """Registry factory ``qp_point_finger``: ``configs/agents/qp_point_finger.yaml`` unless ``model`` names another."""
    return QPAgent(model or CONFIG_DIR / "agents" / "qp_point_finger.yaml")


def make_keep_orientation_agent(model: str | None = None) -> QPAgent:
    """Registry factory ``qp_keep_orientation``: a strong C_rot towards the start (large cup bends)."""
    return QPAgent(model or CONFIG_DIR / "agents" / "qp_keep_orientation.yaml")
