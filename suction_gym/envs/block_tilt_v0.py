"""The simulated block-tilt environment, ``suction_gym/BlockTilt-v0``."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from numpy.typing import NDArray

from suction_gym.config import ConfigError
from suction_gym.perturbations import Perturbation, make_perturbation, sample_perturbation, validate_ranges
from suction_gym.rendering import check_render_mode
from suction_gym.sim.cup_law import CupLaw
from suction_gym.sim.model_builder import SceneIds, build_spec
from suction_gym.sim.seal import ring_seal_limits
from suction_gym.sim.sensor import ForceTorqueSensor
from suction_gym.spaces import OBS_SLICES, OBSERVATION_SIZE, observation_space
from suction_gym.tasks import Task, TaskConfig, load_task_config, make_task

DEFAULT_CAMERA_CONFIG = {"distance": 0.45, "elevation": -12.0, "azimuth": 90.0, "lookat": np.array([0.0, 0.0, 0.05])}


def _rotvec_quat(rotvec: NDArray[np.float64]) -> NDArray[np.float64]:
    quat = np.zeros(4)
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-15:
        quat[0] = 1.0
        return quat
    mujoco.mju_axisAngle2Quat(quat, rotvec / angle, angle)
    return quat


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
    same. ``info["seal_wrench"]`` is then the finger's wrench on the block at its tip
    (tool axes), ``info["sealed"]`` is False and ``info["seal_margin"]`` is ``-inf``.
    Analysis and results: ``docs/point_finger.md``.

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
    The block rests flat on the (possibly offset) table, the cup sealed at
    ``finger_offset`` on its top (on the pad, if any), the wrist at its nominal start
    (raised by the pad's thickness), the system settled for 0.2 s with the wrist still.
    A table offset therefore starts with the cup compressed (or stretched) by it.

    ## Episode End
    Termination on a failure, ``info["failure"]`` one of ``"seal_broken"``,
    ``"edge_slipped"`` (the pivot edge slid 5 mm), ``"block_lifted"`` (the pivot edge
    left the table by 3 mm), ``"block_fell"`` (tilt 35° past the target or 20° about
    another axis). Truncation after ``max_episode_steps`` (the reference's steps plus
    20 hold steps: 80 for 60°). ``info["is_success"]``: the reference finished, the
    angle within 3° of the target, no failure.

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
    | `render_mode`      | None      | "rgb_array" (headless: MUJOCO_GL=egl) or "human"        |
    | `width`, `height`  | 640, 480  | render size                                             |

    Unknown arguments and unknown keys of `perturbation` / `randomize` raise an error
    naming them. With the point finger, `pad_thickness` is refused (no pad model) and
    `cup_stiffness_scale` scales the finger's tip stiffness.
    `reset(options={"perturbation": {...}})` sets one episode's values.

    ## Version History
    * v0: initial version; the `effector` argument (point finger) added within v0, the
      suction-cup default unchanged.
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
        cup_law: CupLaw | None = None,
        effector: str = "suction_cup",
        finger_friction: float | None = None,
    ) -> None:
        self.config = load_task_config(task)
        self.task: Task = make_task(self.config, finger_offset, tilt_direction, target_angle_deg, effector,
                                    finger_friction)
        self._finger = self.task.effector == "point_finger"
        self._base_perturbation = make_perturbation(perturbation)
        self._ranges = validate_ranges(randomize)
        self.max_episode_steps = int(max_episode_steps or self.task.max_episode_steps)
        if self.max_episode_steps <= 0:
            raise ConfigError(f"max_episode_steps must be positive, got {max_episode_steps}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        check_render_mode(render_mode)  # a display for "human", else EGL/OSMesa chosen before the renderer loads
        self.cup_law = cup_law or CupLaw.default()
        self._spec = build_spec(self.config, self.task, self.cup_law)
        control = self.config.control
        frame_skip = int(round(control.period / control.timestep))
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
        self.ids = SceneIds.from_model(self.model)
        self._nominal = {
            "table_pos": self.model.geom_pos[self.ids.table_geom].copy(),
            "block_mass": float(self.model.body_mass[self.ids.block_body]),
            "block_inertia": self.model.body_inertia[self.ids.block_body].copy(),
            "block_friction": self.model.geom_friction[self.ids.block_geom].copy(),
            "table_friction": self.model.geom_friction[self.ids.table_geom].copy(),
            "pad_pos": self.model.body_pos[self.ids.pad_body].copy(),
            "seal_eq_data": self.model.eq_data[self.ids.seal_eq].copy() if not self._finger else None,
            "pad_geom_size": self.model.geom_size[self.ids.pad_geom].copy(),
            "pad_geom_pos": self.model.geom_pos[self.ids.pad_geom].copy(),
            "tendon_stiffness": self.model.tendon_stiffness[list(self.ids.cup_tendons)].copy(),
            "tendon_stiffnesspoly": self.model.tendon_stiffnesspoly[list(self.ids.cup_tendons)].copy(),
            "finger_stiffness": self.model.jnt_stiffness[self._finger_joints()].copy() if self._finger else None,
        }
        self._world_from_task = np.asarray(self.task.world_from_task)
        self._true_seal = ring_seal_limits(self.config.seal.vacuum_force, self.config.cup.lip_radius,
                                           self.config.seal.friction)
        self._seal_A = np.asarray(self._true_seal.A)
        self._seal_A_weight = self._seal_A[:, :3] * (-self.config.cup.lip_mass * self.config.gravity)
        # the lip's weight in its own frame is -m g (world z in lip axes) = -m g R[2, :]
        self._lip_weight = -self.config.cup.lip_mass * self.config.gravity
        self._seal_b = np.asarray(self._true_seal.b)
        self._sensor = ForceTorqueSensor(self.config, self.task)
        n_move = max(1, int(round(control.motion_fraction * frame_skip)))
        self._check_every = max(1, control.seal_check_every)
        interpolate_every = max(1, control.interpolate_every)
        if self._finger:
            interpolate_every = max(1, self.config.finger.interpolate_every)
        # (fraction of the step's motion done, physics steps to run at that wrist pose)
        self._motion_chunks: list[tuple[float, int]] = []
        for start in range(0, n_move, interpolate_every):
            chunk = min(interpolate_every, n_move - start)
            fraction = (start + chunk) / n_move
            if control.motion_profile == "smoothstep":
                fraction = fraction * fraction * (3.0 - 2.0 * fraction)
            elif control.motion_profile != "linear":
                raise ConfigError(f"control.motion_profile must be 'linear' or 'smoothstep', got "
                                  f"{control.motion_profile!r}")
            self._motion_chunks.append((fraction, chunk))
        self._quat_buffer = np.zeros(4)
        self._chunk_fractions = np.array([fraction for fraction, _ in self._motion_chunks])
        self._x_axis = np.array([1.0, 0.0, 0.0])
        # views into mjData, bound once: the hot loop reads them every few physics steps
        adr = self.ids.lip_sensor_adr
        self._lip_sensor = self.data.sensordata[adr:adr + 6]
        self._lip_world_z = self.data.xmat[self.ids.lip_body, 6:9]
        self._eq_active = self.data.eq_active
        mocap = self.ids.wrist_mocap
        self._mocap_pos = self.data.mocap_pos[mocap]
        self._mocap_quat = self.data.mocap_quat[mocap]
        self._finger_offset = self.model.body_pos[self.ids.lip_body].copy() if self._finger else None
        self._frame_quat = np.zeros(4)
        mujoco.mju_mat2Quat(self._frame_quat, np.ascontiguousarray(self._world_from_task).ravel())
        self._frame_quat_inverse = self._frame_quat * np.array([1.0, -1.0, -1.0, -1.0])
        self.perturbation = self._base_perturbation
        self._step_count = 0
        self._failure: str | None = None
        self._edge_start_list = [[0.0] * 3, [0.0] * 3]
        self._edge_object = np.asarray(self.task.edge_points_object)
        block, table = self.ids.block_geom, self.ids.table_geom
        self._block_table_pair = {(block, table), (table, block)}
        failure = self.config.failure
        self._fall_angle = self.task.target_angle + np.deg2rad(failure.fall_angle_margin_deg)
        self._off_axis_limit = np.deg2rad(failure.off_axis_deg)
        self._success_tolerance = np.deg2rad(failure.success_tolerance_deg)
        self._last_obs = np.zeros(OBSERVATION_SIZE)

    # ------------------------------------------------------------------ model set-up
    def _initialize_simulation(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        model = self._spec.compile()
        data = mujoco.MjData(model)
        return model, data

    def _finger_joints(self) -> list[int]:
        """Joint ids of the point finger's three slides."""
        first = int(np.flatnonzero(self.model.jnt_qposadr == self.ids.cup_qpos)[0])
        return [first, first + 1, first + 2]

    def _apply_perturbation(self, p: Perturbation) -> None:
        """Write one episode's true values into the model (from the nominal ones)."""
        m, ids, nominal = self.model, self.ids, self._nominal
        if self._finger:
            self._apply_finger_perturbation(p)
            return
        m.geom_pos[ids.table_geom] = nominal["table_pos"] + np.array([0.0, 0.0, p.table_z_offset])
        m.body_mass[ids.block_body] = nominal["block_mass"] * p.mass_scale
        m.body_inertia[ids.block_body] = nominal["block_inertia"] * p.mass_scale
        friction = nominal["block_friction"].copy()
        if p.friction is not None:
            friction[0] = p.friction
        m.geom_friction[ids.block_geom] = friction
        table_friction = nominal["table_friction"].copy()
        if p.friction is not None:
            table_friction[0] = p.friction
        m.geom_friction[ids.table_geom] = table_friction
        tendons = list(ids.cup_tendons)
        m.tendon_stiffness[tendons] = nominal["tendon_stiffness"] * p.cup_stiffness_scale
        m.tendon_stiffnesspoly[tendons] = nominal["tendon_stiffnesspoly"] * p.cup_stiffness_scale
        thickness = p.pad_thickness
        m.body_pos[ids.pad_body] = nominal["pad_pos"] + np.array([0.0, 0.0, thickness])
        size = nominal["pad_geom_size"].copy()
        size[1] = max(thickness / 2.0, 1e-4)
        m.geom_size[ids.pad_geom] = size
        m.geom_pos[ids.pad_geom] = np.array([0.0, 0.0, -size[1]])
        solref = self.config.pad.solref if thickness > 0.0 else self.config.seal.solref
        m.eq_solref[ids.seal_eq] = solref
        self._sensor.set_perturbation(p)
        # masses changed: refresh the derived constants; mj_setConst would also re-derive
        # the seal weld's relative pose from the current state, so restore the engaged one
        mujoco.mj_setConst(m, self.data)
        m.eq_data[ids.seal_eq] = nominal["seal_eq_data"]

    def _apply_finger_perturbation(self, p: Perturbation) -> None:
        """The point finger's episode: table, mass, friction, tip stiffness; no pad, no seal."""
        if p.pad_thickness != 0.0:
            raise ConfigError("perturbation pad_thickness: the point finger has no pad model (effector='point_finger')")
        m, ids, nominal = self.model, self.ids, self._nominal
        m.geom_pos[ids.table_geom] = nominal["table_pos"] + np.array([0.0, 0.0, p.table_z_offset])
        m.body_mass[ids.block_body] = nominal["block_mass"] * p.mass_scale
        m.body_inertia[ids.block_body] = nominal["block_inertia"] * p.mass_scale
        for geom, key in ((ids.block_geom, "block_friction"), (ids.table_geom, "table_friction")):
            friction = nominal[key].copy()
            if p.friction is not None:
                friction[0] = p.friction
            m.geom_friction[geom] = friction
        m.jnt_stiffness[self._finger_joints()] = nominal["finger_stiffness"] * p.cup_stiffness_scale
        self._sensor.set_perturbation(p)
        mujoco.mj_setConst(m, self.data)

    # ------------------------------------------------------------------ gymnasium API
    def reset_model(self) -> NDArray[np.float64]:
        """Draw the episode's perturbation, place the scene and let it settle."""
        options = getattr(self, "_reset_options", None) or {}
        base = self._base_perturbation
        if "perturbation" in options:
            base = make_perturbation(options["perturbation"], base)
        p = sample_perturbation(self._ranges, self.np_random, base) if self._ranges else base
        self.perturbation = p
        self._apply_perturbation(p)
        d, ids = self.data, self.ids
        qpos = self.init_qpos.copy()
        qpos[ids.block_qpos + 2] += p.table_z_offset
        # the robot believes the nominal table: a higher one compresses the cup (or the finger's tip)
        qpos[ids.cup_qpos + 2] = -p.table_z_offset if not self._finger else -max(p.table_z_offset, 0.0)
        self.set_state(qpos, np.zeros(self.model.nv))
        d.mocap_pos[ids.wrist_mocap] = self._world_from_task @ self.task.initial_wrist_position + np.array(
            [0.0, 0.0, p.pad_thickness]
        )
        d.mocap_quat[ids.wrist_mocap] = self._task_to_world_quat(self.task.initial_wrist_quat)
        if not self._finger:
            d.eq_active[ids.seal_eq] = True
        self._step_count = 0
        self._failure = None
        settle = int(round(self.config.control.settle_time / self.model.opt.timestep))
        self._run_physics(settle, None)
        mujoco.mj_forward(self.model, d)
        self._edge_start_list = self._edge_points_world().tolist()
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
        try:
            return super().reset(seed=seed, options=options)
        finally:
            self._reset_options = None

    def step(self, action: NDArray[np.floating]) -> tuple[NDArray[np.float64], float, bool, bool, dict[str, Any]]:
        """Move the wrist by the scaled twist increment over one control period."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (6,):
            raise ValueError(f"action must have shape (6,), got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action must be finite, got {action.tolist()}")
        action = np.clip(action, -1.0, 1.0)
        twist = action * self.task.action_scale
        self._move_wrist(self._world_from_task @ twist[:3], self._world_from_task @ twist[3:])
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

    # ------------------------------------------------------------------ physics
    def _move_wrist(self, delta_position: NDArray[np.float64], delta_rotvec: NDArray[np.float64]) -> None:
        """Move the mocap wrist by the increment over the control period (see ``ControlConfig``).

        By default at constant velocity over the whole period, as a robot streaming
        set-points does: a steady command moves the wrist without accelerations, which
        keeps the tilt quasi-static as the paper assumes. The wrist's set-point is
        updated every ``interpolate_every`` physics steps (10 ms): smooth for the cup,
        and cheap enough that the environment adds little over raw physics.

        The point finger's tip is held where it was at each set-point jump, its slides
        taking up the jump, so that its springs then drag it along with a velocity:
        MuJoCo's friction acts on velocities, and a tip teleported with the mocap wrist
        would slide over the block unresisted. Its set-point moves every physics step
        (``FingerConfig.interpolate_every``): a 10 ms jump of the stiff tip's spring would
        ask more of the friction than the motion itself.
        """
        model, d = self.model, self.data
        mocap_pos, mocap_quat = self._mocap_pos, self._mocap_quat
        start_quat = mocap_quat.copy()
        positions = mocap_pos + self._chunk_fractions[:, None] * delta_position
        angle = math.sqrt(float(delta_rotvec @ delta_rotvec))
        axis = delta_rotvec / angle if angle > 0 else self._x_axis
        quat_step = self._quat_buffer
        check_every, check_seal = self._check_every, self._check_seal
        done = 0
        finger = self._finger
        for (fraction, chunk), position in zip(self._motion_chunks, positions, strict=True):
            tip = self._finger_tip_world() if finger else None
            mocap_pos[:] = position
            mujoco.mju_axisAngle2Quat(quat_step, axis, fraction * angle)
            mujoco.mju_mulQuat(mocap_quat, quat_step, start_quat)
            if finger:
                self._hold_finger_tip(tip)
            mujoco.mj_step(model, d, nstep=chunk)
            done += chunk
            if done % check_every == 0:
                check_seal()
        self._run_physics(self.frame_skip - done, done)

    def _finger_tip_world(self) -> NDArray[np.float64]:
        """The point finger's body origin (its tip) in the world, from the wrist pose and its slides."""
        rotation = np.zeros(9)
        mujoco.mju_quat2Mat(rotation, self._mocap_quat)
        q = self.data.qpos[self.ids.cup_qpos:self.ids.cup_qpos + 3]
        return self._mocap_pos + rotation.reshape(3, 3) @ (self._finger_offset + q)

    def _hold_finger_tip(self, tip: NDArray[np.float64]) -> None:
        """Set the finger's slides so that its tip stays at ``tip`` (world) for the new wrist pose."""
        rotation = np.zeros(9)
        mujoco.mju_quat2Mat(rotation, self._mocap_quat)
        adr = self.ids.cup_qpos
        self.data.qpos[adr:adr + 3] = rotation.reshape(3, 3).T @ (tip - self._mocap_pos) - self._finger_offset

    def _run_physics(self, n_steps: int, done: int | None) -> None:
        """Step with the wrist still, checking the seal every few steps."""
        done = done or 0
        while n_steps > 0:
            chunk = min(n_steps, self._check_every - done % self._check_every)
            mujoco.mj_step(self.model, self.data, nstep=chunk)
            n_steps -= chunk
            done += chunk
            self._check_seal()

    def _seal_wrench(self) -> NDArray[np.float64]:
        """Wrench the cup exerts on the block at the lip, contact frame (Fz > 0 pushes).

        The lip sensor reads the wrench the cup's joints exert on the lip; the lip (nearly
        massless) passes it on through the seal, together with its own weight. The
        weight's 0.15 N mm moment about the lip centre is left out. For the point finger
        the same at its tip (tool axes): what its slides pass on through the contact.
        """
        wrench = self._lip_sensor.copy()
        wrench[:3] += self._lip_weight * self._lip_world_z
        return wrench

    def _check_seal(self) -> None:
        """Break the seal for good once the lip wrench leaves the true limits ``A W <= b``."""
        eq_active, seal = self._eq_active, self.ids.seal_eq
        if seal < 0 or not eq_active[seal]:
            return
        # A W <= b with W = sensor + lip weight, folded: A_s s + A_z z <= b
        if (self._seal_A @ self._lip_sensor + self._seal_A_weight @ self._lip_world_z > self._seal_b).any():
            eq_active[seal] = False
            if self._failure is None:
                self._failure = "seal_broken"

    # ------------------------------------------------------------------ observation
    def _task_to_world_quat(self, quat_task: NDArray[np.float64]) -> NDArray[np.float64]:
        out = np.zeros(4)
        mujoco.mju_mulQuat(out, self._frame_quat, np.asarray(quat_task, dtype=np.float64))
        return out

    def _wrist_pose_task(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Wrist position and orientation in the task frame, quaternion in the tool-down hemisphere."""
        position = self._world_from_task.T @ self._mocap_pos
        quat = np.zeros(4)
        mujoco.mju_mulQuat(quat, self._frame_quat_inverse, self._mocap_quat)
        if quat[1] < 0.0:  # dot product with TOOL_DOWN_QUAT = (0, 1, 0, 0)
            quat = -quat
        return position, quat

    def _get_obs(self) -> NDArray[np.float64]:
        position, quat = self._wrist_pose_task()
        wrench = self._sensor.read(self.data, self.ids, self.np_random)
        obs = np.empty(OBSERVATION_SIZE)
        obs[OBS_SLICES["wrist_pos"]] = position
        obs[OBS_SLICES["wrist_quat"]] = quat
        obs[OBS_SLICES["wrench"]] = wrench
        obs[OBS_SLICES["reference"]] = self.task.reference_angle(self._step_count + 1)
        obs[OBS_SLICES["phase"]] = self._step_count / self.max_episode_steps
        return obs

    # ------------------------------------------------------------------ ground truth
    def block_rotation_task(self) -> NDArray[np.float64]:
        rotation = self.data.xmat[self.ids.block_body].reshape(3, 3)
        return self._world_from_task.T @ rotation

    def object_angle(self) -> float:
        """True tilt of the block about the pivot edge (task +y), rad."""
        rotation = self.block_rotation_task()
        return float(np.arctan2(-rotation[2, 0], rotation[0, 0]))

    def _edge_points_world(self) -> NDArray[np.float64]:
        d, body = self.data, self.ids.block_body
        rotation = d.xmat[body].reshape(3, 3)
        return d.xpos[body] + self._edge_object @ rotation.T

    def _edge_normal_forces(self, edge_world: list[list[float]]) -> NDArray[np.float64]:
        """Normal force of the table on each end of the pivot edge, N.

        Reads the contacts' normal rows of ``efc_force`` (elliptic cones: the first row
        of a contact is its normal force) for the block-table contacts within 1 cm of
        an edge end. Scalar Python: a handful of contacts, cheaper than numpy calls.
        """
        d = self.data
        forces = [0.0, 0.0]
        if d.ncon == 0:
            return np.zeros(2)
        contacts = d.contact
        pair = self._block_table_pair
        efc_force = d.efc_force
        for geoms, position, address in zip(
            contacts.geom.tolist(), contacts.pos.tolist(), contacts.efc_address.tolist(), strict=True
        ):
            if address < 0 or (geoms[0], geoms[1]) not in pair:
                continue
            best, best_distance = 0, np.inf
            for k, point in enumerate(edge_world):
                distance = ((position[0] - point[0]) ** 2 + (position[1] - point[1]) ** 2
                            + (position[2] - point[2]) ** 2)
                if distance < best_distance:
                    best, best_distance = k, distance
            if best_distance <= 1e-4:
                forces[best] += float(efc_force[address])
        return np.array(forces)

    def _get_info(self) -> dict[str, Any]:
        """Ground truth of the step: angle, edge slip and forces, seal wrench, failure."""
        limits = self.config.failure
        d, body = self.data, self.ids.block_body
        w = self._world_from_task
        # block rotation in the task frame: world_from_task is a rotation about z by 0 or pi
        r = d.xmat[body].tolist()
        sign = w[0, 0]
        # rows 0 and 1 of the task-frame rotation flip sign with the frame; row 2 does not
        r00, r20, r11 = sign * r[0], r[6], sign * r[4]
        angle = math.atan2(-r20, r00)
        off_axis = math.acos(max(-1.0, min(1.0, r11)))
        edge = self._edge_points_world().tolist()
        start = self._edge_start_list
        slip = max(math.hypot(edge[k][0] - start[k][0], edge[k][1] - start[k][1]) for k in (0, 1))
        lift = min(edge[0][2], edge[1][2]) - self.perturbation.table_z_offset
        seal_wrench = self._seal_wrench()
        sealed = not self._finger and bool(d.eq_active[self.ids.seal_eq])
        seal_margin = float((self._seal_b - self._seal_A @ seal_wrench).min() / self._seal_b[0]) \
            if sealed else -math.inf
        if self._failure is None:
            if lift > limits.lift_height:
                self._failure = "block_lifted"
            elif slip > limits.edge_slip:
                self._failure = "edge_slipped"
            elif angle > self._fall_angle or off_axis > self._off_axis_limit:
                self._failure = "block_fell"
        reference_done = self._step_count >= len(self.task.reference_angles)
        success = (
            reference_done
            and self._failure is None
            and abs(angle - self.task.target_angle) <= self._success_tolerance
        )
        return {
            "object_angle": angle,
            "target_angle": self.task.target_angle,
            "reference_angle": self.task.reference_angle(self._step_count),
            "edge_slip": slip,
            "edge_lift": lift,
            "edge_normal_forces": self._edge_normal_forces(edge),
            "seal_wrench": seal_wrench,
            "seal_margin": seal_margin,
            "sealed": sealed,
            "is_success": bool(success),
            "failure": self._failure,
            "step": self._step_count,
        }

    def _reward(self, info: dict[str, Any]) -> tuple[float, dict[str, float]]:
        """Dense tracking reward with penalties; the terms go to ``info["reward_terms"]``."""
        weights = self.config.reward
        error = (info["object_angle"] - info["reference_angle"]) / math.radians(weights.tracking_scale_deg)
        fx, fy, fz = info["seal_wrench"][:3].tolist()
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
