"""The simulated block-tilt environment, ``suction_gym/BlockTilt-v0``."""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from numpy.typing import NDArray

from suction_gym.config import ConfigError, from_dict
from suction_gym.perturbations import make_perturbation, sample_perturbation, validate_ranges
from suction_gym.rendering import check_render_mode
from suction_gym.sim.cup_law import CupLaw, resolve_cup_law
from suction_gym.sim.effectors import make_effector
from suction_gym.sim.scene import Scene
from suction_gym.spaces import OBS_SLICES, OBSERVATION_SIZE, checked_action, observation_space
from suction_gym.tasks import StartConfig, Task, TaskConfig, load_task_config, make_task

DEFAULT_CAMERA_CONFIG = {"distance": 0.45, "elevation": -12.0, "azimuth": 90.0, "lookat": np.array([0.0, 0.0, 0.05])}


class BlockTiltEnv(MujocoEnv):
    """A suction cup on a robot's wrist tilts a block about one of its edges on a table.

    ## Description
    The task of "Manipulation with Suction Cups using External Contacts" (Cheng et al.):
    a compliant vacuum cup is sealed on the top face of a block resting on a table, and
    the robot rotates the block about its pivot edge to a target angle (default 60°)
    while the edge sticks to the table. The cup is soft (a force-deformation law fitted
    to the real cup, nonlinear and coupled, applied by MuJoCo at every physics step),
    it can pull as well as push, and its seal breaks when the contact wrench leaves the
    ring-of-contacts limits (vacuum about 12 N). Presets: ``light`` (the paper's 76.8 mm
    wooden cube, 0.108 kg) and ``heavy`` (54.5 x 62 x 50 mm metal block, 0.978 kg).

    ``effector="point_finger"`` mounts a rigid point finger instead of the cup (the
    paper's comparison, Sec. 7.4): a hemispherical tip (radius 5 mm) at the lip's place
    with Coulomb friction ``finger_friction`` (default 0.5) on the block, stiff in
    translation (5e4 N/m per axis, the deflection of a fingertip and its sensor), rigid
    in rotation, no suction: it pushes and rubs but cannot pull. The F/T sensor is the
    same. ``info["contact_wrench"]`` is then the finger's wrench on the block at its tip
    (tool axes), ``info["sealed"]`` is False, ``info["seal_margin"]`` is ``-inf`` and
    ``info["cup_bend"]`` is 0. Analysis and results: ``docs/point_finger.md``. Each
    effector is a class (:mod:`suction_gym.sim.effectors`); the simulated truth lives in
    ``env.unwrapped.scene`` (:class:`~suction_gym.sim.scene.Scene`), whose named
    accessors (wrist pose, object angle, edge points, contact wrench, seal, cup
    displacement and bend, F/T reading) are the public way to read it.

    The task frame has its origin on the nominal table top below the block's centre,
    z up and x towards the pivot edge, so the tilt is a rotation about +y for either
    ``tilt_direction``. ``env.unwrapped.task`` is the nominal task (a frozen
    :class:`~suction_gym.tasks.Task`): block, cup contact point and frame, pivot-edge
    points, table height, friction, the seal's wrench constraints ``A W <= b``, the
    reference trajectory and the action bounds. The true, perturbed values never reach
    the observation.

    ## Action Space
    ``Box(-1, 1, (6,), float32)``: a twist increment of the wrist (tool frame origin)
    per control step, in the task frame, scaled by the per-step bounds (default 5 mm
    and 0.1 rad). The wrist moves there smoothly within the control
    period (0.05 s) at constant velocity. Out-of-range actions are clipped; NaN or infinite
    actions raise ``ValueError`` before the simulation is touched.

    | Num | Action                                     | Unit (times bound) |
    |-----|--------------------------------------------|--------------------|
    | 0-2 | wrist translation increment x, y, z        | m (5 mm)           |
    | 3-5 | wrist rotation increment (rotation vector) | rad (0.1 rad)      |

    ## Observation Space
    ``Box(-inf, inf, (15,), float64)``; named slices in ``suction_gym.OBS_SLICES``:

    | Slice             | Observation                                                    | Unit  |
    |-------------------|----------------------------------------------------------------|-------|
    | 0:3 `wrist_pos`   | wrist (tool frame) position in the task frame                  | m     |
    | 3:7 `wrist_quat`  | wrist orientation in the task frame, (w, x, y, z), hemisphere  |       |
    |                   | of the tool-down pose (0, 1, 0, 0)                             |       |
    | 7:10 `force`      | F/T force in the tool frame, cup weight compensated            | N     |
    | 10:13 `torque`    | F/T torque about the tool origin, tool frame, compensated      | N m   |
    | 13 `reference`    | reference tilt angle for the next step                         | rad   |
    | 14 `phase`        | steps taken / episode length                                   |       |

    The F/T reading is what the cup exerts on the robot (pushing into the block reads
    Fz < 0 in the tool frame, whose z points into the block), with the preset's noise
    (std 0.04 N, 1.5 N mm) and bias. Only what a real rig measures is observed.

    ## Rewards
    ``reward = tracking - force - slip - liftoff - failure``, each term in
    ``info["reward_terms"]``: tracking ``exp(-(e / 5°)^2)`` of the angle error to the
    reference; a penalty on the seal force beyond 20 N; on the pivot edge's slip (per
    mm); on the pivot edge lifting; and 20 on a failure.

    ## Starting State
    As on the real rig (the preset's ``start``, :class:`~suction_gym.tasks.StartConfig`):
    the block rests flat on the true (possibly offset) table, the wrist waits above
    ``finger_offset`` at the pose the robot believes (the nominal start, 5 mm higher),
    the F/T sensor is tared, the wrist moves down at 10 mm/s until the sensor reads a
    5 N push, the vacuum seals the cup as its lip touches the block (or the pad, if
    any), and the system settles for 0.2 s with the wrist still. The first observation
    is what the rig sees after sealing: table and pad errors show up as a wrist lower or
    higher than believed, with the preload. ``start={"procedure": "instant"}`` restores
    the former, non-physical start (the cup placed sealed, its compression written from
    the table error, the wrist at the believed start raised by the pad).
    What the sensor read in free space at the tare (the mean of ``start.tare_samples``
    readings: the bias plus averaged noise) is ``env.unwrapped.free_space_reading``, the
    value a rig operator biases the sensor with; the observations are not biased with it
    (None for the instant start).

    ## Episode End
    Termination on a failure, ``info["failure"]`` one of ``"seal_broken"``,
    ``"edge_slipped"`` (the pivot edge slid 5 mm), ``"block_lifted"`` (the pivot edge
    left the table by 3 mm), ``"block_fell"`` (tilt 35° past the target or 20° about
    another axis). Truncation after ``max_episode_steps`` (the reference's steps plus
    20 hold steps: 80 for 60°). ``info["is_success"]``: the reference finished with the
    angle within the task's tolerance of the target (``failure.success_tolerance_deg``,
    3°), the seal never broke, the pivot edge never slid more than
    ``failure.success_edge_slip`` (2 mm) nor lifted more than ``failure.success_edge_lift``
    (1 mm), and no failure. ``info["failure_reasons"]`` lists what stands against a success
    so far (the failure, ``"seal_broken"``, ``"edge_slipped"``, ``"block_lifted"``,
    ``"off_target"``), measured by the episode's extremes in ``info`` (see Info).

    ## Info
    ``reset`` and ``step`` return the truth of the simulation in ``info`` (for evaluation
    and logging; an agent must not read it). SI units; every angle is in radians.

    | Key                  | Value                                                              | Unit   |
    |----------------------|--------------------------------------------------------------------|--------|
    | `object_angle`       | the block's true tilt about the pivot edge                         | rad    |
    | `target_angle`       | the final tilt of the reference                                    | rad    |
    | `reference_angle`    | the reference tilt after the steps taken                           | rad    |
    | `edge_slip`          | largest horizontal travel of a pivot-edge end since the start      | m      |
    | `edge_lift`          | height of the lower pivot-edge end above the true table            | m      |
    | `edge_normal_forces` | (2,) the table's normal force on each end of the pivot edge        | N      |
    | `contact_wrench`     | (6,) the effector's wrench on the block at its contact point, in   | N, N m |
    |                      | its axes (the cup's contact frame; the finger's tool axes), Fz > 0 |        |
    |                      | pushes                                                             |        |
    | `seal_wrench`        | deprecated alias of `contact_wrench` (the same array), v0 only     | N, N m |
    | `seal_margin`        | the seal limits' slack, normalised: 1 unloaded, 0 at the break;    | 1      |
    |                      | ``-inf`` when not sealed (always for the point finger)             |        |
    | `sealed`             | the cup holds the block by suction                                 | bool   |
    | `cup_bend`           | the cup's true bend: norm of the x, y part of the rotation vector  | rad    |
    |                      | of its displacement (0 for the point finger)                       |        |
    | `is_success`         | the reference finished and `failure_reasons` is empty              | bool   |
    | `failure_reasons`    | what stands against a success so far (see Episode End)             | list   |
    | `max_edge_slip`      | largest `edge_slip` of the episode so far                          | m      |
    | `max_edge_lift`      | largest `edge_lift` of the episode so far                          | m      |
    | `max_push`           | largest Fz of `contact_wrench` of the episode so far               | N      |
    | `max_contact_force`  | largest norm of the force of `contact_wrench` so far               | N      |
    | `seal_broken`        | the seal broke in this episode                                     | bool   |
    | `failure`            | None or the failure's name (see Episode End)                       | str    |
    | `step`               | control steps taken                                                |        |
    | `reward_terms`       | ``step`` only: the reward's terms (see Rewards); they sum to it    |        |
    | `perturbation`       | ``reset`` only: the episode's true values, a `Perturbation`        | SI     |

    ## Arguments
    ``gymnasium.make("suction_gym/BlockTilt-v0", **kwargs)`` with

    | Parameter          | Default   | Description                                             |
    |--------------------|-----------|---------------------------------------------------------|
    | `task`             | "light"   | preset name, YAML path or a `TaskConfig`                |
    | `finger_offset`    | preset's  | cup position on the top face towards the pivot edge, m  |
    | `tilt_direction`   | "cw"      | "cw" or "ccw" in the world                              |
    | `target_angle_deg` | 60        | final tilt; reference of 1° per step up to it           |
    | `perturbation`     | None      | fixed true values, see `suction_gym.Perturbation`       |
    | `randomize`        | None      | `{key: [low, high]}` drawn per episode                  |
    | `max_episode_steps`| reference | steps before truncation                                 |
    | `effector`         | "suction_cup" | "suction_cup" or "point_finger" (rigid, push only)  |
    | `finger_friction`  | preset's (0.5) | the point finger's friction on the block (point finger only) |
    | `start`            | preset's  | overrides of the start procedure (`StartConfig`), e.g. `{"preload": 3.0}` |
    | `render_mode`      | None      | "rgb_array", "depth_array" (offscreen; without a display |
    |                    |           | EGL, else OSMesa: `suction_gym.rendering`) or "human"    |
    |                    |           | (a window: needs a display)                              |
    | `width`, `height`  | 640, 480  | render size, pixels                                     |
    | `camera_name`      | "front"   | the model's camera for "rgb_array" / "depth_array"; None: the free |
    |                    |           | camera of `DEFAULT_CAMERA_CONFIG` ("human" always uses it) |
    | `cup_law`          | None      | the simulated cup's force-deformation law, a `suction_gym.sim.cup_law.CupLaw` |
    |                    |           | or a law file's path (`scripts/fit_cup_law.py --out`); |
    |                    |           | None: the law fitted to the real cup (`CupLaw.default()`) |

    Unknown arguments and unknown keys of `perturbation` / `randomize` raise an error
    naming them. With the point finger, `pad_thickness` is refused (no pad model) and
    `cup_stiffness_scale` scales the finger's tip stiffness.
    `reset(options={"perturbation": {...}})` sets one episode's values.

    ## Version History
    * v0: initial version; the `effector` argument (point finger) added within v0, the
      suction-cup default unchanged. Within v0: ``info["contact_wrench"]`` and
      ``info["cup_bend"]`` added; ``info["seal_wrench"]`` is a deprecated alias of
      ``contact_wrench`` (the same array), kept for this version only. The start became the
      rig's approach (``start``; the former start as ``start={"procedure": "instant"}``) and
      ``is_success`` also requires no slip beyond 2 mm and no lift beyond 1 mm
      (``failure_reasons`` and the episode's extremes added to ``info``). The cup stops where
      its bellows go solid (``CupConfig.solid_length``); the foam pad is a linear-elastic layer
      whose compliance follows its thickness (``PadConfig``), built into environments given a
      ``pad_thickness`` at construction. The step runs compiled (``Scene.stepping = "compiled"``,
      the default where numba is installed): observations, rewards and flags bitwise as before;
      ``info["cup_bend"]`` may differ in its last bit (``docs/simulation.md``, "Reading the truth").
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 20}

    def __init__(
        self,
        task: str | TaskConfig = "light",
        finger_offset: float | None = None,
        tilt_direction: str = "cw",
        target_angle_deg: float = 60.0,
        perturbation: Mapping[str, Any] | None = None,
        randomize: Mapping[str, Any] | None = None,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        camera_name: str | None = "front",
        cup_law: CupLaw | str | os.PathLike[str] | None = None,
        effector: str = "suction_cup",
        finger_friction: float | None = None,
        start: Mapping[str, Any] | None = None,
    ) -> None:
        self.config = load_task_config(task)
        if start:
            if not isinstance(start, Mapping):
                raise ConfigError(f"start must be a mapping of StartConfig keys, got {type(start).__name__}")
            merged = {**dataclasses.asdict(self.config.start), **start}
            self.config = dataclasses.replace(self.config, start=from_dict(StartConfig, merged, where="start"))
        self.task: Task = make_task(self.config, finger_offset, tilt_direction, target_angle_deg, effector,
                                    finger_friction)
        self._base_perturbation = make_perturbation(perturbation)
        self._ranges = validate_ranges(randomize)
        self.max_episode_steps = int(max_episode_steps or self.task.max_episode_steps)
        if self.max_episode_steps <= 0:
            raise ConfigError(f"max_episode_steps must be positive, got {max_episode_steps}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        check_render_mode(render_mode)  # a display for "human", else EGL/OSMesa chosen before the renderer loads
        self.cup_law = resolve_cup_law(cup_law)
        effector_object = make_effector(self.task.effector, self.config, self.task,
                                        cup_law=self.cup_law if self.task.effector == "suction_cup" else None)
        #: the simulated truth: model, data, ids, effector, sensor and their accessors
        # the pad's compliant layer (5 joints) only where a pad may be glued on: its episodes cost more
        compliant_pad = self._base_perturbation.pad_thickness > 0.0 or "pad_thickness" in self._ranges
        self.scene = Scene(self.config, self.task, effector_object, compliant_pad=compliant_pad)
        control = self.config.control
        frame_skip = self.scene.frame_skip
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / (frame_skip * control.timestep)))}
        super().__init__(
            model_path=__file__,  # unused: the model is compiled from an MjSpec
            frame_skip=frame_skip,
            observation_space=observation_space(),
            render_mode=render_mode,
            width=width,
            height=height,
            camera_name=camera_name if render_mode != "human" else None,
            default_camera_config=DEFAULT_CAMERA_CONFIG,
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        self.ids = self.scene.ids
        self._world_from_task = np.asarray(self.task.world_from_task)
        self._action_scale = self.task.action_scale
        self.perturbation = self._base_perturbation
        self._step_count = 0
        self._failure: str | None = None
        failure = self.config.failure
        self._fall_angle = self.task.target_angle + np.deg2rad(failure.fall_angle_margin_deg)
        self._off_axis_limit = np.deg2rad(failure.off_axis_deg)
        self._success_tolerance = np.deg2rad(failure.success_tolerance_deg)
        self._last_obs = np.zeros(OBSERVATION_SIZE)
        self._fresh_truth: NDArray[np.float64] | None = None  # the truth the last observation's call computed
        #: the F/T's free-space reading at the approach's tare (N, N m; None for the instant start)
        self.free_space_reading: NDArray[np.float64] | None = None
        self._reset_extremes()

    # ------------------------------------------------------------------ model set-up
    def _initialize_simulation(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        return self.scene.model, self.scene.data

    # ------------------------------------------------------------------ gymnasium API
    def reset_model(self) -> NDArray[np.float64]:
        """Draw the episode's perturbation, place the scene and let it settle."""
        options = getattr(self, "_reset_options", None) or {}
        base = self._base_perturbation
        if "perturbation" in options:
            base = make_perturbation(options["perturbation"], base)
        p = sample_perturbation(self._ranges, self.np_random, base) if self._ranges else base
        self.perturbation = p
        scene = self.scene
        scene.apply(p)
        if self.config.start.procedure == "approach":
            scene.approach(self.config.start)
            # the free-space reading at the tare, from its own generator: the episode's other draws stay as they were
            self.free_space_reading = scene.sensor.mean_reading(scene.free_space_wrench,
                                                                self.config.start.tare_samples, self._tare_rng)
        else:  # the non-physical instant start
            scene.place()
            self.free_space_reading = None
        self._step_count = 0
        self._failure = None
        self._reset_extremes()
        scene.settle(self.config.control.settle_time)
        self._last_obs = self._get_obs()
        return self._last_obs

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset; ``options={"perturbation": {...}}`` sets this episode's true values."""
        if options:
            unknown = sorted(set(options) - {"perturbation"})
            if unknown:
                raise ConfigError(f"reset options: unknown key(s) {unknown}; known: ['perturbation']")
            make_perturbation(options.get("perturbation"), self._base_perturbation)  # validate first
        self._reset_options = options
        if seed is not None or not hasattr(self, "_tare_rng"):
            self._tare_rng = np.random.default_rng(None if seed is None else [seed, 0x7A2E])
        try:
            return super().reset(seed=seed, options=options)
        finally:
            self._reset_options = None

    def step(self, action: NDArray[np.floating]) -> tuple[NDArray[np.float64], float, bool, bool, dict[str, Any]]:
        """Move the wrist by the scaled twist increment over one control period."""
        scene = self.scene
        if scene.compiled_truth:  # the same step in one compiled call (Scene.step_action)
            array = np.asarray(action, dtype=np.float64)
            if array.shape != (6,) or not scene.step_action(array):
                checked_action(action)  # raises the error of a wrong shape or a value not finite: nothing moved
                raise AssertionError("unreachable: the compiled step refused a finite action")
        else:
            action = checked_action(action)  # finite from here: the two ufuncs are np.clip's result, cheaper
            twist = np.minimum(np.maximum(action, -1.0), 1.0) * self._action_scale
            scene.move_wrist(self._world_from_task @ twist[:3], self._world_from_task @ twist[3:])
        self._step_count += 1
        obs = self._get_obs()
        self._last_obs = obs
        info = self._get_info()
        reward, terms = self._reward(info)
        info["reward_terms"] = terms
        terminated = info["failure"] is not None
        truncated = self._step_count >= self.max_episode_steps and not terminated
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    # ------------------------------------------------------------------ observation
    def _get_obs(self) -> NDArray[np.float64]:
        scene = self.scene
        if scene.compiled_truth:  # the same values and the step's truth in one compiled call (_get_info reads it)
            obs = np.empty(OBSERVATION_SIZE)
            self._fresh_truth = scene.observe_and_truth(obs, self.np_random, self.task.reference_angle(
                self._step_count + 1), self._step_count / self.max_episode_steps)
            return obs
        position, quat = scene.wrist_pose_task()
        wrench = scene.read_ft(self.np_random)
        obs = np.empty(OBSERVATION_SIZE)
        obs[OBS_SLICES["wrist_pos"]] = position
        obs[OBS_SLICES["wrist_quat"]] = quat
        obs[OBS_SLICES["wrench"]] = wrench
        obs[OBS_SLICES["reference"]] = self.task.reference_angle(self._step_count + 1)
        obs[OBS_SLICES["phase"]] = self._step_count / self.max_episode_steps
        return obs

    # ------------------------------------------------------------------ ground truth
    def object_angle(self) -> float:
        """True tilt of the block about the pivot edge (task +y), rad (the scene's)."""
        return self.scene.object_angle()

    def _reset_extremes(self) -> None:
        """The episode's running extremes, measured at every step (and at the reset)."""
        self._max_slip = 0.0
        self._max_lift = -math.inf
        self._max_push = -math.inf
        self._max_force = 0.0

    def _get_info(self) -> dict[str, Any]:
        """Ground truth of the step from the scene: angle, edge slip and forces, contact wrench, failure."""
        limits = self.config.failure
        scene = self.scene
        if scene.compiled_truth:  # the values of the accessors below, from one compiled call (the bend: to ULPs)
            truth, self._fresh_truth = self._fresh_truth, None
            if truth is None:  # no observation since the last step: the truth alone, no noise drawn
                truth = scene.observe_and_truth(np.empty(OBSERVATION_SIZE), None, 0.0, 0.0)
            values = truth.tolist()
            angle, off_axis, fx, fy, fz = values[0:5]
            seal_margin, cup_bend = values[8], values[9]
            edge = [values[12:15], values[15:18]]
            lift, sealed = values[18], values[19] != 0.0
            slip = scene.edge_slip(edge)
            contact_wrench = truth[2:8].copy()
            edge_normal_forces = truth[10:12].copy()
        else:
            angle, off_axis = scene.tilt()
            edge = scene.edge_points_world().tolist()
            slip = scene.edge_slip(edge)
            lift = scene.edge_lift(edge)
            contact_wrench = scene.contact_wrench()
            sealed = scene.sealed()
            seal_margin = scene.seal_margin(contact_wrench)
            edge_normal_forces = scene.edge_normal_forces(edge)
            cup_bend = scene.cup_bend()
            fx, fy, fz = contact_wrench[:3].tolist()
        if self._failure is None:
            if scene.seal_broke:
                self._failure = "seal_broken"
            elif lift > limits.lift_height:
                self._failure = "block_lifted"
            elif slip > limits.edge_slip:
                self._failure = "edge_slipped"
            elif angle > self._fall_angle or off_axis > self._off_axis_limit:
                self._failure = "block_fell"
        self._max_slip = max(self._max_slip, slip)
        self._max_lift = max(self._max_lift, lift)
        self._max_push = max(self._max_push, fz)
        self._max_force = max(self._max_force, math.sqrt(fx * fx + fy * fy + fz * fz))
        reference_done = self._step_count >= len(self.task.reference_angles)
        reasons = self._failure_reasons(angle, reference_done)
        return {
            "object_angle": angle,
            "target_angle": self.task.target_angle,
            "reference_angle": self.task.reference_angle(self._step_count),
            "edge_slip": slip,
            "edge_lift": lift,
            "edge_normal_forces": edge_normal_forces,
            "contact_wrench": contact_wrench,
            "seal_wrench": contact_wrench,  # deprecated alias of contact_wrench, kept for v0
            "seal_margin": seal_margin,
            "sealed": sealed,
            "cup_bend": cup_bend,
            "is_success": bool(reference_done and not reasons),
            "failure_reasons": reasons,
            "max_edge_slip": self._max_slip,
            "max_edge_lift": self._max_lift,
            "max_push": self._max_push,
            "max_contact_force": self._max_force,
            "seal_broken": scene.seal_broke,
            "failure": self._failure,
            "step": self._step_count,
        }

    def _failure_reasons(self, angle: float, reference_done: bool) -> list[str]:
        """Why the episode is not a success so far (empty: a success once the reference is done)."""
        limits = self.config.failure
        reasons = [self._failure] if self._failure is not None else []
        if self.scene.seal_broke and "seal_broken" not in reasons:
            reasons.append("seal_broken")
        if self._max_slip > limits.success_edge_slip and "edge_slipped" not in reasons:
            reasons.append("edge_slipped")
        if self._max_lift > limits.success_edge_lift and "block_lifted" not in reasons:
            reasons.append("block_lifted")
        if reference_done and abs(angle - self.task.target_angle) > self._success_tolerance:
            reasons.append("off_target")
        return reasons

    def _reward(self, info: dict[str, Any]) -> tuple[float, dict[str, float]]:
        """Dense tracking reward with penalties; the terms go to ``info["reward_terms"]``."""
        weights = self.config.reward
        error = (info["object_angle"] - info["reference_angle"]) / math.radians(weights.tracking_scale_deg)
        fx, fy, fz = info["contact_wrench"][:3].tolist()
        force = math.sqrt(fx * fx + fy * fy + fz * fz)
        lift = info["edge_lift"] / self.config.failure.lift_height
        terms = {
            "tracking": math.exp(-error * error),
            "force": -weights.force_weight * max(0.0, force - weights.max_contact_force) / weights.max_contact_force,
            "slip": -weights.slip_weight * info["edge_slip"] / weights.slip_scale,
            "liftoff": -weights.liftoff_weight * min(1.0, max(0.0, lift)),
            "failure": -weights.failure_penalty if info["failure"] is not None else 0.0,
        }
        return sum(terms.values()), terms

    def _get_reset_info(self) -> dict[str, Any]:
        info = self._get_info()
        info["perturbation"] = self.perturbation
        return info
