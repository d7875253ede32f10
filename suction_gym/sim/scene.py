"""The simulated scene: the one owner of the simulated truth (dm_control's ``Physics``).

A :class:`Scene` holds the compiled model, its data, the ids it reads, the nominal
values the perturbations start from, the effector on the wrist and the F/T sensor. It
applies a :class:`~suction_gym.perturbations.Perturbation` (each key acts through
:data:`~suction_gym.perturbations.PERTURBATION_SPECS`), places the scene for a reset,
moves the wrist and steps the physics with the seal checked, and answers the truth
through named accessors: wrist pose in the task frame, block tilt, pivot-edge points,
slip and lift, the effector's contact wrench and seal, the cup's displacement and bend,
the F/T reading. The environment (:class:`~suction_gym.envs.block_tilt_v0.BlockTiltEnv`,
the ``Task`` side: observation, reward, episode logic), the calibration rig and the
hardware twin all step and read the scene through these methods.
"""

from __future__ import annotations

import math
import warnings

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout
from numpy.typing import NDArray

from suction_gym.config import ConfigError
from suction_gym.perturbations import PERTURBATION_SPECS, Perturbation
from suction_gym.sim import kernels
from suction_gym.sim.effectors import Effector
from suction_gym.sim.model_builder import PAD_JOINTS, SceneIds, build_spec
from suction_gym.sim.sensor import ForceTorqueSensor
from suction_gym.tasks import StartConfig, Task, TaskConfig

Array = NDArray[np.float64]


class Scene:
    """The block-tilt scene (or the calibration rig's, ``rig=True``) and its truth.

    Args:
        config: the preset the model is built from.
        task: its nominal task (geometry, frames, start pose).
        effector: what the wrist carries (:func:`~suction_gym.sim.effectors.make_effector`).
        rig: build the calibration rig instead (pad on the table, no block).
        rig_point: the rig's pad position on the table, m (world).
        seal_check_every: physics steps between seal checks (the preset's by default).

    Attributes:
        stepping: (settable) how :meth:`move_wrist` and :meth:`run` step the physics. ``"compiled"``
            (the default where numba is installed) runs the chunk-by-chunk loop in one compiled call
            that steps MuJoCo's C library and checks the seal at its steps (:mod:`suction_gym.sim.kernels`).
            ``"rollout"`` (the default without numba) hands a whole run of physics steps with its wrist set-points to
            MuJoCo in one call (``mujoco.rollout``), checks the seal on the sensor values
            MuJoCo recorded at the check steps, and re-runs the period chunk by chunk
            only when the seal broke in it. ``"python"`` steps chunk by chunk in Python
            (a set-point, ``mj_step`` of the chunk, a seal check). All three give bitwise the
            same trajectory (the compiled and the one-call checks are the same test, equal to
            rounding: only a check within rounding of the seal's limit could tell them
            apart). An effector with set-point hooks (the point finger) and the
            calibration rig's scene always step chunk by chunk.
    """

    def __init__(
        self,
        config: TaskConfig,
        task: Task,
        effector: Effector,
        *,
        rig: bool = False,
        rig_point: tuple[float, float, float] = (0.0, 0.0, 0.0),
        seal_check_every: int | None = None,
        compliant_pad: bool = False,
    ) -> None:
        self.config = config
        self.task = task
        self.effector = effector
        self.rig = rig
        self.compliant_pad = compliant_pad and not rig
        self.spec = build_spec(config, task, effector, rig=rig, rig_point=rig_point, compliant_pad=self.compliant_pad)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        self.ids = SceneIds.from_model(self.model, effector, rig=rig)
        self.sensor = ForceTorqueSensor(config, task)
        effector.bind(self)
        self.init_qpos = self.data.qpos.copy()
        m, ids = self.model, self.ids
        self._nominal_table_pos = m.geom_pos[ids.table_geom].copy()
        self._nominal_table_friction = m.geom_friction[ids.table_geom].copy()
        self._nominal_pad_pos = m.body_pos[ids.pad_body].copy()
        self._nominal_pad_size = m.geom_size[ids.pad_geom].copy()
        self._pad_joints = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name) for name, _, _ in PAD_JOINTS]
        self._pad_joints = [j for j in self._pad_joints if j >= 0]
        if not rig:
            self._nominal_block_mass = float(m.body_mass[ids.block_body])
            self._nominal_block_inertia = m.body_inertia[ids.block_body].copy()
            self._nominal_block_friction = m.geom_friction[ids.block_geom].copy()
        self.perturbation = Perturbation()
        self.edge_start: list[list[float]] = [[0.0] * 3, [0.0] * 3]
        self.world_from_task = np.asarray(task.world_from_task)
        self._frame_quat = np.zeros(4)
        mujoco.mju_mat2Quat(self._frame_quat, np.ascontiguousarray(self.world_from_task).ravel())
        self._frame_quat_inverse = self._frame_quat * np.array([1.0, -1.0, -1.0, -1.0])
        self._edge_object = np.asarray(task.edge_points_object)
        if not rig:
            self._block_table_pair = {(ids.block_geom, ids.table_geom), (ids.table_geom, ids.block_geom)}
        control = config.control
        self.check_every = max(1, control.seal_check_every if seal_check_every is None else seal_check_every)
        self.frame_skip = int(round(control.period / control.timestep))
        self._plan_motion()
        # views into mjData, bound once: the hot loop reads them every few physics steps
        mocap = ids.wrist_mocap
        self._mocap_pos = self.data.mocap_pos[mocap]
        self._mocap_quat = self.data.mocap_quat[mocap]
        self._quat_buffer = np.zeros(4)
        self._x_axis = np.array([1.0, 0.0, 0.0])
        if not rig:
            self._block_xpos = self.data.xpos[ids.block_body]
            self._block_from_world = self.data.xmat[ids.block_body].reshape(3, 3).T  # world_from_block.T
        self.stepping = "compiled" if kernels.AVAILABLE else "rollout"
        self._bind_rollout()
        self._bind_compiled()

    def _plan_motion(self) -> None:
        """The wrist's set-points within one control period: (fraction of the motion, physics steps)."""
        control = self.config.control
        n_move = max(1, int(round(control.motion_fraction * self.frame_skip)))
        interpolate_every = self.effector.interpolate_every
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
        self._chunk_fractions = np.array([fraction for fraction, _ in self._motion_chunks])
        # the same period as one MuJoCo rollout: the set-point of each physics step (the last one
        # holds after the motion) and the steps after which the chunked loop checks the seal
        rows: list[int] = []
        checks: list[int] = []
        done = 0
        for k, (_, chunk) in enumerate(self._motion_chunks):
            rows += [k] * chunk
            done += chunk
            if done % self.check_every == 0:
                checks.append(done - 1)
        rows += [len(self._motion_chunks) - 1] * (self.frame_skip - done)
        checks += [step - 1 for step in self._run_checks(self.frame_skip - done, done)]
        self._period_rows = np.array(rows, dtype=np.intp)
        self._period_checks = np.array(checks, dtype=np.intp)

    @property
    def stepping(self) -> str:
        """``"rollout"`` or ``"python"`` (see the class docstring)."""
        return self._stepping

    @stepping.setter
    def stepping(self, value: str) -> None:
        if value not in ("compiled", "rollout", "python"):
            raise ValueError(f"stepping must be 'compiled', 'rollout' or 'python', got {value!r}")
        if value == "compiled" and not kernels.AVAILABLE:
            raise ValueError("stepping 'compiled' needs numba and MuJoCo's shared library (use 'rollout')")
        self._stepping = value

    @property
    def compiled_truth(self) -> bool:
        """The environment's step and truth run as two compiled calls (:meth:`step_action`,
        :meth:`observe_and_truth`): the cup's scene with ``stepping="compiled"``."""
        return self._truth_kernels and self._stepping == "compiled"

    def _steps_in_one_call(self) -> bool:
        effector = self.effector
        rollout = self._stepping == "rollout" or (self._stepping == "compiled" and self.rig)  # the rig: no kernels
        return rollout and not effector.setpoint_hooks and effector.records_seal

    def _steps_compiled(self) -> bool:
        return self._stepping == "compiled" and not self.effector.setpoint_hooks and not self.rig

    def _bind_compiled(self) -> None:
        """What the kernels (:mod:`~suction_gym.sim.kernels`) read, bound once, and the kernels compiled (or loaded)."""
        self._truth_kernels = kernels.AVAILABLE and self.effector.name == "suction_cup" and not self.rig
        if not kernels.AVAILABLE:
            return
        m, d, ids = self.model, self.data, self.ids
        self._model_address = kernels.struct_address(m)
        self._data_address = kernels.struct_address(d)
        self._move_segments = kernels.period_segments(self._motion_chunks, self.frame_skip, self.check_every)
        self._seal_arguments = self.effector.seal_signals()
        if not self._truth_kernels:
            return
        w = np.asarray(self.world_from_task)
        if not np.array_equal(np.abs(w) @ np.ones(3), np.ones(3)) or not np.isin(w, (-1.0, 0.0, 1.0)).all():
            raise ValueError("the compiled step needs world_from_task to be a signed permutation (a turn by k pi / 2)")
        self._world_from_task_c = np.ascontiguousarray(w)
        seal, eq_active, contact, world_z, A, A_weight, b = self._seal_arguments
        constants, integers = kernels.step_constants(
            np.asarray(self.task.action_scale, dtype=np.float64), self._world_from_task_c, self._chunk_fractions, A,
            A_weight, b, self._model_address, self._data_address, seal, self._move_segments)
        self._step_arguments = (constants, integers, self._mocap_pos, self._mocap_quat, eq_active, contact, world_z)
        ft, mount_z, weight_z, com_z, self._sensor_bias, self._sensor_std = self.sensor.signals(d, ids)
        sensor = np.concatenate([[weight_z, com_z], self._sensor_bias, self._sensor_std])
        self._truth_constants = kernels.truth_constants(
            self._world_from_task_c, self._frame_quat_inverse, self._edge_object,
            -self.config.cup.lip_mass * self.config.gravity, sensor, A, b)
        self._sensor_values = self._truth_constants[kernels.SENSOR:kernels.SENSOR + 14]
        indices = np.zeros(10, dtype=np.int64)
        indices[[kernels.MOCAP, kernels.FT_ADR, kernels.MOUNT, kernels.BLOCK, kernels.CONTACT_ADR, kernels.EFFECTOR,
                 kernels.HINGE_ADR, kernels.SEAL, kernels.BLOCK_GEOM, kernels.TABLE_GEOM]] = [
            ids.wrist_mocap, ids.ft_sensor_adr, ids.mount_body, ids.block_body, ids.contact_sensor_adr,
            ids.effector_body, ids.effector_qpos + 3, seal, ids.block_geom, ids.table_geom]
        self._truth_arguments = (self._truth_constants, indices, d.xpos, d.xmat, d.sensordata, d.qpos, d.mocap_pos,
                                 d.mocap_quat, eq_active)
        self._approach_arguments = (ft, mount_z, weight_z, d.xpos[ids.effector_body], d.xpos[ids.pad_body],
                                    d.xmat[ids.pad_body], seal, eq_active, contact, world_z, A, A_weight, b)
        self._truth = np.zeros(kernels.TRUTH_SIZE)
        self._scratch_obs, self._no_noise = np.zeros(15), np.zeros(6)
        self._warm_up()

    def _warm_up(self) -> None:
        """Call each kernel once on inputs that change nothing: compiled (or loaded from numba's cache) now, not in
        an episode's first step; the contact arrays in both layouts MuJoCo's views take (contiguous up to one)."""
        with warnings.catch_warnings():  # numba's advice on np.dot of a strided column: that is the product we want
            warnings.simplefilter("ignore", kernels.PERFORMANCE_WARNING)
            self._warm_up_kernels()

    def _warm_up_kernels(self) -> None:
        assert kernels.step_action(np.full(6, np.nan), *self._step_arguments) == -1
        kernels.step_period(self._model_address, self._data_address, self._mocap_pos, self._mocap_quat,
                            np.zeros(3), self._x_axis, 0.0, self._chunk_fractions, np.zeros((0, 3), dtype=np.int64),
                            *self._seal_arguments)
        layouts = [(np.zeros((0, 2), np.int32), np.zeros((0, 3)), np.zeros(0, np.int32)),
                   (np.zeros((2, 4), np.int32)[:, :2], np.zeros((2, 6))[:, :3], np.full(4, -1, np.int32)[::2])]
        for geom, position, address in layouts:
            kernels.observe_and_truth(self._scratch_obs, self._truth, self._no_noise, 0.0, 0.0, 0.0,
                                      *self._truth_arguments, geom, position, address, np.zeros(1))
        scratch, ids = mujoco.MjData(self.model), self.ids  # the approach steps: on a throw-away copy of the data
        seal, adr = self._approach_arguments[6], ids.contact_sensor_adr
        kernels.approach(kernels.struct_address(self.model), kernels.struct_address(scratch),
                         scratch.mocap_pos[ids.wrist_mocap], 0.0, -1.0, math.inf, 0.0,
                         scratch.sensordata[ids.ft_sensor_adr:ids.ft_sensor_adr + 6], scratch.xmat[ids.mount_body, 6:9],
                         0.0, scratch.xpos[ids.effector_body], scratch.xpos[ids.pad_body], scratch.xmat[ids.pad_body],
                         seal, scratch.eq_active, scratch.sensordata[adr:adr + 6], scratch.xmat[ids.effector_body, 6:9],
                         *self._approach_arguments[10:])

    def step_action(self, action: Array) -> bool:
        """The environment's step (:attr:`compiled_truth`): the wrist by the clipped, scaled task twist ``action``.

        One compiled call (:func:`~suction_gym.sim.kernels.step_action`): bitwise
        ``move_wrist(world_from_task @ twist[:3], world_from_task @ twist[3:])`` with
        ``twist = clip(action, -1, 1) * task.action_scale``. False, with nothing moved, when
        ``action`` is not finite.
        """
        status = kernels.step_action(action, *self._step_arguments)
        if status == 1:
            self.effector.seal_broke = True
        return status >= 0

    def observe_and_truth(self, obs: Array, rng: np.random.Generator | None, reference: float,
                          phase: float) -> Array:
        """The observation into ``obs`` (15) and the step's truth, in one compiled call (:attr:`compiled_truth`).

        ``obs`` as the environment's ``_get_obs`` builds it (F/T noise drawn from ``rng``;
        None: no draw, no noise). Returns a view, overwritten by the next call,
        ``kernels.TRUTH_SIZE`` values: tilt, off-axis angle, contact wrench (6), seal margin,
        cup bend, edge normal forces (2), edge points (2 x 3), edge lift, sealed (1 or 0) --
        the values of :meth:`tilt`, :meth:`contact_wrench`, :meth:`seal_margin`,
        :meth:`cup_bend`, :meth:`edge_normal_forces`, :meth:`edge_points_world`,
        :meth:`edge_lift` and :meth:`sealed`: bitwise, except the bend (a few ULPs,
        :mod:`~suction_gym.sim.kernels`).
        """
        d = self.data
        noise = self._no_noise if rng is None else rng.normal(0.0, 1.0, 6)
        contacts = d.contact
        kernels.observe_and_truth(obs, self._truth, noise, reference, phase, self.perturbation.table_z_offset,
                                  *self._truth_arguments, contacts.geom, contacts.pos, contacts.efc_address,
                                  d.efc_force)
        return self._truth

    def _step_compiled(self, delta_position: Array, axis: Array, angle: float, segments: NDArray[np.int64]) -> None:
        if kernels.step_period(self._model_address, self._data_address, self._mocap_pos, self._mocap_quat,
                               delta_position, axis, angle, self._chunk_fractions, segments, *self._seal_arguments):
            self.effector.seal_broke = True

    def _run_checks(self, n_steps: int, done: int) -> list[int]:
        """The step counts (from the period's start) after which :meth:`run` checks the seal."""
        checks = []
        while n_steps > 0:
            chunk = min(n_steps, self.check_every - done % self.check_every)
            n_steps -= chunk
            done += chunk
            checks.append(done)
        return checks

    def _bind_rollout(self) -> None:
        """Buffers for stepping a period in one ``mujoco.rollout`` call (:attr:`stepping`).

        MuJoCo's rollout resets the data before it loads the start state, so the controls
        carry everything of the user state the scene sets: the seal's ``eq_active`` and the
        wrist's mocap pose, per physics step. Its warning counters are carried over by hand.
        """
        m, d = self.model, self.data
        state = mujoco.mjtState
        self._control_spec = int(state.mjSTATE_EQ_ACTIVE | state.mjSTATE_MOCAP_POS | state.mjSTATE_MOCAP_QUAT)
        self._restart_spec = int(state.mjSTATE_INTEGRATION)
        self._initial_spec = int(state.mjSTATE_FULLPHYSICS)
        ncontrol = mujoco.mj_stateSize(m, self._control_spec)
        pos = m.neq + 3 * self.ids.wrist_mocap
        quat = m.neq + 3 * m.nmocap + 4 * self.ids.wrist_mocap
        self._control_pos, self._control_quat = slice(pos, pos + 3), slice(quat, quat + 4)
        self._setpoints = np.zeros((len(self._motion_chunks), ncontrol))
        self._control = np.zeros((1, self.frame_skip, ncontrol))
        self._initial = np.zeros((1, mujoco.mj_stateSize(m, self._initial_spec)))
        self._warmstart = np.zeros((1, m.nv))
        self._restart = np.zeros(mujoco.mj_stateSize(m, self._restart_spec))
        self._recorded = np.zeros((1, self.frame_skip, m.nsensordata))
        self._warning_number, self._warning_lastinfo = d.warning.number, d.warning.lastinfo
        self._warnings = (np.zeros_like(self._warning_number), np.zeros_like(self._warning_lastinfo))
        self._rollout_pool: mj_rollout.Rollout | None = None  # made on first use
        self._models, self._datas = [m], [d]

    def _rollout(self, control: Array, n_steps: int, recorded: Array) -> None:
        """``n_steps`` physics steps in one MuJoCo call with per-step ``control`` (1 x n x ncontrol).

        Records the sensor values after every step into ``recorded`` (1 x n x nsensordata)
        and leaves the data as ``n_steps`` calls of ``mj_step`` would, bit for bit.
        """
        m, d = self.model, self.data
        if self._rollout_pool is None:
            self._rollout_pool = mj_rollout.Rollout(nthread=0)
        mujoco.mj_getState(m, d, self._initial[0], self._initial_spec)
        self._warmstart[0] = d.qacc_warmstart
        number, lastinfo = self._warnings
        np.copyto(lastinfo, self._warning_lastinfo)
        np.copyto(number, self._warning_number)
        self._rollout_pool.rollout_.rollout(self._models, self._datas, n_steps, self._control_spec, self._initial,
                                            self._warmstart, control, None, recorded, None)
        # the rollout's reset cleared the earlier warnings: count them again, keep their info where none came
        if any(number.tolist()):
            unchanged = self._warning_number == 0
            self._warning_number += number
            self._warning_lastinfo[unchanged] = lastinfo[unchanged]

    # ------------------------------------------------------------------ perturbations (the modders)
    def apply(self, perturbation: Perturbation) -> None:
        """Write one episode's true values into the model and the sensor, from the nominal ones.

        Every key acts through its declaration in :data:`~suction_gym.perturbations.PERTURBATION_SPECS`.
        A refused value (the point finger has no pad) raises before the model changes.
        """
        self.effector.validate(perturbation)  # refuses what it cannot model, before anything changes
        for spec in PERTURBATION_SPECS.values():
            value = getattr(perturbation, spec.name)
            if spec.scene is not None:
                spec.scene(self, value)
            if spec.sensor is not None:
                spec.sensor(self.sensor, value)
        self.perturbation = perturbation
        if self._truth_kernels:  # the episode's bias and noise std, as the kernel reads them
            self._sensor_values[2:8] = self._sensor_bias
            self._sensor_values[8:14] = self._sensor_std
        # masses changed: refresh the derived constants (the effector restores what it must keep)
        mujoco.mj_setConst(self.model, self.data)
        self.effector.after_set_const()

    def set_table_offset(self, offset: float) -> None:
        """The table ``offset`` m higher than nominal (``table_z_offset``)."""
        self.model.geom_pos[self.ids.table_geom] = self._nominal_table_pos + np.array([0.0, 0.0, offset])

    def set_pad(self, thickness: float) -> None:
        """A foam pad of ``thickness`` m on the block's top: the seal surface rises (``pad_thickness``)."""
        m, ids = self.model, self.ids
        if thickness > 0.0 and not self.compliant_pad:
            raise ConfigError("perturbation pad_thickness: this environment was built without the pad's compliant "
                              "layer; give pad_thickness in its perturbation= or randomize= (not only at a reset)")
        self.effector.set_pad(thickness)
        if self.compliant_pad:
            self._set_pad_compliance(thickness)
        m.body_pos[ids.pad_body] = self._nominal_pad_pos + np.array([0.0, 0.0, thickness])
        size = self._nominal_pad_size.copy()
        size[1] = max(thickness / 2.0, 1e-4)
        m.geom_size[ids.pad_geom] = size
        m.geom_pos[ids.pad_geom] = np.array([0.0, 0.0, -size[1]])

    def _set_pad_compliance(self, thickness: float) -> None:
        """The foam layer's joint springs for ``thickness`` (``PadConfig``: E A / t, G A / t, E I / t)."""
        pad, m = self.config.pad, self.model
        t = max(thickness, pad.min_thickness)
        r = self.config.cup.lip_radius
        area, inertia = math.pi * r * r, math.pi * r ** 4 / 4.0
        shear = pad.modulus / (2.0 * (1.0 + pad.poisson))
        stiffness = [shear * area / t, shear * area / t, pad.modulus * area / t,
                     pad.modulus * inertia / t, pad.modulus * inertia / t]
        dt = m.opt.timestep
        for joint, k in zip(self._pad_joints, stiffness, strict=True):
            armature = 4.0 * k * dt * dt  # omega dt = 0.5: stable at the timestep
            dof = m.jnt_dofadr[joint]
            m.jnt_stiffness[joint] = k
            m.dof_armature[dof] = armature
            m.dof_damping[dof] = 2.0 * pad.damping_ratio * math.sqrt(k * armature)

    def scale_block_mass(self, scale: float) -> None:
        """The block's mass and inertia times ``scale`` (``mass_scale``)."""
        if self.rig:
            return
        m, ids = self.model, self.ids
        m.body_mass[ids.block_body] = self._nominal_block_mass * scale
        m.body_inertia[ids.block_body] = self._nominal_block_inertia * scale

    def set_friction(self, mu: float | None) -> None:
        """Block and table friction ``mu`` (None: nominal) (``friction``)."""
        m, ids = self.model, self.ids
        geoms = [(ids.table_geom, self._nominal_table_friction)]
        if not self.rig:
            geoms.insert(0, (ids.block_geom, self._nominal_block_friction))
        for geom, nominal in geoms:
            friction = nominal.copy()
            if mu is not None:
                friction[0] = mu
            m.geom_friction[geom] = friction

    @property
    def table_height(self) -> float:
        """The true table-top height in the task frame, m (the nominal is 0)."""
        return self.perturbation.table_z_offset

    # ------------------------------------------------------------------ reset
    def place(self, *, wrist: bool = True, engage: bool = True) -> None:
        """Put the block flat on the (true) table and the effector on it, for the current perturbation.

        ``engage``: the effector sealed on the block, compressed (or stretched) by the
        table error, as the robot believes the nominal table (the instant start);
        otherwise at rest with the seal off. ``wrist``: the wrist at its nominal start,
        raised by the pad's thickness; otherwise where it is. Records the pivot edge's
        start for :meth:`edge_slip`.
        """
        p = self.perturbation
        d, ids = self.data, self.ids
        qpos = self.init_qpos.copy()
        if not self.rig:
            qpos[ids.block_qpos + 2] += p.table_z_offset
        self.effector.place(qpos, p.table_z_offset, loaded=engage)
        d.qpos[:] = qpos
        d.qvel[:] = 0.0
        mujoco.mj_forward(self.model, d)
        if wrist:
            d.mocap_pos[ids.wrist_mocap] = self.world_from_task @ self.task.initial_wrist_position + np.array(
                [0.0, 0.0, p.pad_thickness]
            )
            d.mocap_quat[ids.wrist_mocap] = self.task_to_world_quat(self.task.initial_wrist_quat)
        self.effector.engage(engage)
        self.effector.seal_broke = False
        self.mark_edge_start()

    def approach(self, start: StartConfig) -> float:
        """The rig's start (``StartConfig``, ``"approach"``): down at slow speed until the preload; returns the push, N.

        The block lies flat on the true table, the effector at rest with the seal off, the
        wrist at the believed start (the nominal task's) raised by ``start.clearance``.
        The F/T sensor is tared there. The wrist then moves straight down at
        ``start.approach_speed``, one physics step at a time; the cup seals as its lip
        reaches the seal surface (the point finger simply touches); the wrist stops at the
        first step where the tared reading's push reaches ``start.preload``. The approach
        through free air is not simulated step by step: nothing touches there and the
        effector moves rigidly with the wrist, so the wrist jumps to 0.5 mm above the
        true surface (or starts there, if the true surface is above the believed start:
        a higher table or a pad, which a real robot's faster move would have hit).

        Raises:
            RuntimeError: no preload within ``start.max_travel`` past the touch.
        """
        self.place(wrist=False, engage=False)
        d = self.data
        mocap_pos, mocap_quat = self._mocap_pos, self._mocap_quat
        mocap_pos[:] = self.world_from_task @ self.task.initial_wrist_position + np.array([0.0, 0.0, start.clearance])
        mocap_quat[:] = self.task_to_world_quat(self.task.initial_wrist_quat)
        mujoco.mj_forward(self.model, d)
        gap = self.contact_gap()
        if gap > 0.0005:  # the free flight down to 0.5 mm above the surface
            mocap_pos[2] -= gap - 0.0005
        elif gap < 0.0005:  # the true surface is above the believed start
            mocap_pos[2] += 0.0005 - gap
        mujoco.mj_forward(self.model, d)
        tare = self.ft_wrench()
        self.free_space_wrench = tare.copy()  # what the sensor reads (before bias and noise) where it is tared
        step = start.approach_speed * self.model.opt.timestep
        effector = self.effector
        limit = 0.0005 + start.max_travel
        if self.compiled_truth:  # the same loop, compiled (kernels.approach)
            reached, push, broke = kernels.approach(self._model_address, self._data_address, mocap_pos, step, limit,
                                                    float(start.preload), float(tare[2]), *self._approach_arguments)
            if broke:
                effector.seal_broke = True
        else:
            reached, push = self._approach_steps(float(tare[2]), step, limit, start.preload)
        if reached:
            return push
        raise RuntimeError(f"start: the {effector.name} did not read the {start.preload} N preload within "
                           f"{1e3 * start.max_travel:.1f} mm past the surface (push {push:.2f} N)")

    def _approach_steps(self, tare_z: float, step: float, limit: float, preload: float) -> tuple[bool, float]:
        """The approach's physics steps in Python: (preload reached, push N)."""
        effector, model, d, mocap_pos = self.effector, self.model, self.data, self._mocap_pos
        travel, push = 0.0, 0.0
        while True:
            mocap_pos[2] -= step
            travel += step
            mujoco.mj_step(model, d)
            effector.on_approach()
            effector.check_seal()
            push = float(tare_z - self.ft_wrench()[2])  # pushing reads Fz < 0 in the tool frame
            if push >= preload:
                return True, push
            if travel > limit:
                return False, push

    def contact_gap(self) -> float:
        """Distance from the effector's contact point to the seal surface (the pad's top), along its normal, m."""
        d, ids = self.data, self.ids
        normal = d.xmat[ids.pad_body].reshape(3, 3)[:, 2]
        return float((d.xpos[ids.effector_body] - d.xpos[ids.pad_body]) @ normal)

    def settle(self, seconds: float) -> None:
        """Run the physics for ``seconds`` with the wrist still, then record the pivot edge's start."""
        self.run(int(round(seconds / self.model.opt.timestep)))
        mujoco.mj_forward(self.model, self.data)
        self.mark_edge_start()

    def mark_edge_start(self) -> None:
        """The pivot edge's current points become the reference of :meth:`edge_slip`."""
        if not self.rig:
            self.edge_start = self.edge_points_world().tolist()

    # ------------------------------------------------------------------ stepping
    @property
    def seal_broke(self) -> bool:
        """Whether the seal broke since the last :meth:`place`."""
        return self.effector.seal_broke

    def check_seal(self) -> bool:
        """Break the seal for good once its limits are exceeded; True when it broke just now."""
        return self.effector.check_seal()

    def run(self, n_steps: int, done: int = 0) -> None:
        """Step the physics ``n_steps`` with the wrist still, checking the seal every few steps.

        ``done``: physics steps already run in this period (keeps the checks on their grid).
        """
        if n_steps <= 0:
            return
        if self._steps_compiled():
            segments = kernels.period_segments([], n_steps, self.check_every, done, hold_only=True)
            self._step_compiled(self._x_axis, self._x_axis, 0.0, segments)
            return
        if self._steps_in_one_call():
            m, d = self.model, self.data
            mujoco.mj_getState(m, d, self._restart, self._restart_spec)
            control = np.empty((1, n_steps, self._control.shape[2]))
            mujoco.mj_getState(m, d, control[0, 0], self._control_spec)
            control[0, 1:] = control[0, 0]
            recorded = np.empty((1, n_steps, m.nsensordata))
            self._rollout(control, n_steps, recorded)
            checks = np.array(self._run_checks(n_steps, done), dtype=np.intp) - done - 1
            if not self.effector.seal_exceeded(recorded[0, checks]):
                return
            mujoco.mj_setState(m, d, self._restart, self._restart_spec)  # the seal broke: again, chunk by chunk
        self._run_chunked(n_steps, done)

    def _run_chunked(self, n_steps: int, done: int) -> None:
        check_every, check_seal = self.check_every, self.effector.check_seal
        model, data = self.model, self.data
        while n_steps > 0:
            chunk = min(n_steps, check_every - done % check_every)
            mujoco.mj_step(model, data, nstep=chunk)
            n_steps -= chunk
            done += chunk
            check_seal()

    def move_wrist(self, delta_position: Array, delta_rotvec: Array) -> None:
        """Move the mocap wrist by the world-frame increment over one control period.

        By default at constant velocity over the whole period, as a robot streaming
        set-points does: a steady command moves the wrist without accelerations, which
        keeps the tilt quasi-static as the paper assumes. The set-point is updated every
        ``interpolate_every`` physics steps (the effector's: 10 ms for the cup), smooth
        for the cup and cheap enough that the environment adds little over raw physics.
        The whole period is one MuJoCo call unless :attr:`stepping` says otherwise.
        """
        angle = math.sqrt(float(delta_rotvec @ delta_rotvec))
        axis = delta_rotvec / angle if angle > 0 else self._x_axis
        if self._steps_compiled():
            self._step_compiled(delta_position, axis, angle, self._move_segments)
            return
        mocap_pos, mocap_quat = self._mocap_pos, self._mocap_quat
        start_quat = mocap_quat.copy()
        positions = mocap_pos + self._chunk_fractions[:, None] * delta_position
        if not self._steps_in_one_call():
            self._move_wrist_chunked(positions, axis, angle, start_quat)
            return
        m, d = self.model, self.data
        mujoco.mj_getState(m, d, self._restart, self._restart_spec)
        setpoints = self._setpoints
        mujoco.mj_getState(m, d, setpoints[0], self._control_spec)
        setpoints[1:] = setpoints[0]
        setpoints[:, self._control_pos] = positions
        quat_step, quat_column = self._quat_buffer, self._control_quat
        for row, (fraction, _) in zip(setpoints, self._motion_chunks, strict=True):
            mujoco.mju_axisAngle2Quat(quat_step, axis, fraction * angle)
            mujoco.mju_mulQuat(row[quat_column], quat_step, start_quat)
        np.take(setpoints, self._period_rows, axis=0, out=self._control[0])
        recorded = self._recorded
        self._rollout(self._control, self.frame_skip, recorded)
        if self.effector.seal_exceeded(recorded[0, self._period_checks]):  # the seal broke: again, chunk by chunk
            mujoco.mj_setState(m, d, self._restart, self._restart_spec)
            self._move_wrist_chunked(positions, axis, angle, start_quat)

    def _move_wrist_chunked(self, positions: Array, axis: Array, angle: float, start_quat: Array) -> None:
        """The period in Python, chunk by chunk: a set-point, ``mj_step`` of the chunk, a seal check."""
        model, d = self.model, self.data
        mocap_pos, mocap_quat = self._mocap_pos, self._mocap_quat
        quat_step = self._quat_buffer
        effector = self.effector
        check_every, check_seal = self.check_every, effector.check_seal
        done = 0
        for (fraction, chunk), position in zip(self._motion_chunks, positions, strict=True):
            token = effector.begin_setpoint()
            mocap_pos[:] = position
            mujoco.mju_axisAngle2Quat(quat_step, axis, fraction * angle)
            mujoco.mju_mulQuat(mocap_quat, quat_step, start_quat)
            effector.end_setpoint(token)
            mujoco.mj_step(model, d, nstep=chunk)
            done += chunk
            if done % check_every == 0:
                check_seal()
        self._run_chunked(self.frame_skip - done, done)

    # ------------------------------------------------------------------ frames
    def task_to_world_quat(self, quat_task: Array) -> Array:
        """A task-frame orientation (w, x, y, z) in the world."""
        out = np.zeros(4)
        mujoco.mju_mulQuat(out, self._frame_quat, np.asarray(quat_task, dtype=np.float64))
        return out

    def wrist_pose_task(self) -> tuple[Array, Array]:
        """Wrist (tool frame) position and orientation in the task frame, quaternion in the tool-down hemisphere."""
        position = self.world_from_task.T @ self._mocap_pos
        quat = np.zeros(4)
        mujoco.mju_mulQuat(quat, self._frame_quat_inverse, self._mocap_quat)
        if quat[1] < 0.0:  # dot product with TOOL_DOWN_QUAT = (0, 1, 0, 0)
            quat = -quat
        return position, quat

    # ------------------------------------------------------------------ the block
    def block_rotation_task(self) -> Array:
        """The block's rotation in the task frame (task_from_block)."""
        world_from_block = self.data.xmat[self.ids.block_body].reshape(3, 3)
        return self.world_from_task.T @ world_from_block

    def object_angle(self) -> float:
        """True tilt of the block about the pivot edge (task +y), rad."""
        rotation = self.block_rotation_task()
        return float(np.arctan2(-rotation[2, 0], rotation[0, 0]))

    def tilt(self) -> tuple[float, float]:
        """(tilt about task +y, angle between the block's y axis and the task's), rad; scalar Python."""
        # world_from_task is a rotation about z by 0 or pi: rows 0 and 1 of the task-frame
        # rotation flip sign with the frame; row 2 does not
        r = self.data.xmat[self.ids.block_body].tolist()
        sign = self.world_from_task[0, 0]
        r00, r20, r11 = sign * r[0], r[6], sign * r[4]
        return math.atan2(-r20, r00), math.acos(max(-1.0, min(1.0, r11)))

    def edge_points_world(self) -> Array:
        """The pivot edge's two ends in the world (2 x 3), m."""
        return self._block_xpos + self._edge_object @ self._block_from_world  # views of mjData bound once

    def edge_slip(self, edge: list[list[float]]) -> float:
        """Largest horizontal travel of an edge end since :meth:`mark_edge_start`, m."""
        (a, b), (a0, b0) = edge, self.edge_start
        return max(math.hypot(a[0] - a0[0], a[1] - a0[1]), math.hypot(b[0] - b0[0], b[1] - b0[1]))

    def edge_lift(self, edge: list[list[float]]) -> float:
        """Height of the lower edge end above the true table, m."""
        return min(edge[0][2], edge[1][2]) - self.table_height

    def edge_normal_forces(self, edge_world: list[list[float]]) -> Array:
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

    # ------------------------------------------------------------------ the effector and the sensor
    def contact_wrench(self) -> Array:
        """The effector's wrench on the object at its contact point, its axes (Fz > 0 pushes)."""
        return self.effector.contact_wrench()

    def sealed(self) -> bool:
        """Whether the effector holds the object by suction now."""
        return self.effector.sealed()

    def seal_margin(self, wrench: Array) -> float:
        """The seal's normalised slack for ``wrench`` (1 unloaded, 0 at the break; ``-inf`` unsealed)."""
        return self.effector.seal_margin(wrench)

    def cup_displacement(self) -> Array | None:
        """The cup's true displacement X (rigid end in the contact frame); None without a cup."""
        return self.effector.displacement()

    def cup_bend(self) -> float:
        """The cup's true bend, rad (0 without a cup)."""
        return self.effector.bend()

    def ft_wrench(self) -> Array:
        """The noise-free, weight-compensated F/T reading: the effector's wrench on the robot, tool frame."""
        return self.sensor.true_wrench(self.data, self.ids)

    def read_ft(self, rng: np.random.Generator) -> Array:
        """One F/T reading: compensated wrench plus the episode's bias and noise (drawn from ``rng``)."""
        return self.sensor.read(self.data, self.ids, rng)
