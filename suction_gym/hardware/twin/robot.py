"""The twin's robot and scene: the ABB controller's state and a MuJoCo scene moved in real time.

:class:`TwinRobot` owns the simulated scene (``gymnasium.make("suction_gym/BlockTilt-v0")``'s
unwrapped model) and everything that happens on the robot's side of the wires: motors,
RAPID execution and digital outputs (what RWS switches), the wrist following the EGM
set-point after ``robot_lag_cycles`` within speed limits, one EGM cycle of physics per
:meth:`TwinRobot.cycle`, and the vacuum: the output off releases the seal, on seals
once the lip sits on its seat. Poses are in the simulation's world frame; the EGM
controller converts them to the EGM frame. One lock guards the scene: every device
thread reads it through the methods here.
"""

from __future__ import annotations

import math
import threading
import urllib.parse
from collections import deque
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from suction_gym.hardware.config import RealRigConfig
from suction_gym.hardware.drivers.egm import EGM_CYCLE
from suction_gym.hardware.geometry import (
    Pose,
    matrix_to_quat,
    quat_angle,
    quat_mul,
    quat_normalize,
    quat_slerp,
    quat_to_rotvec,
    rotvec_to_quat,
)

Array = np.ndarray


def signal_key(path: str) -> str:
    """A digital signal's name as the controller keys it (``Local/DRV_1/DO_VACUUM``), from a URL path or a config."""
    return urllib.parse.unquote(path.strip("/"))


class TwinRobot:
    """The robot, its controller's state and the scene it acts on (see the module docstring).

    Args:
        rig: the rig config (task, vacuum signal, and ``rig.twin``: robot speed, lag,
            seal engagement, initial motors / RAPID / vacuum state, scene perturbation, seed).
    """

    def __init__(self, rig: RealRigConfig) -> None:
        cfg = rig.twin
        self.config = cfg
        # the instant start: the cup seated on its pad, whose relative pose is the seal's seat below;
        # the twin's robot then approaches and seals through its own EGM and vacuum logic
        env = gym.make("suction_gym/BlockTilt-v0", task=rig.task, finger_offset=rig.finger_offset,
                       tilt_direction=rig.tilt_direction, target_angle_deg=rig.target_angle_deg,
                       perturbation=cfg.perturbation or None, start={"procedure": "instant"})
        self.sim: Any = env.unwrapped
        self.sim.reset(seed=cfg.seed)
        self.model, self.data, self.ids = self.sim.model, self.sim.data, self.sim.ids
        self.task = self.sim.task
        self.lock = threading.RLock()
        self._substeps = max(1, int(round(EGM_CYCLE / self.model.opt.timestep)))
        self._check_every = max(1, self.sim.config.control.seal_check_every)
        self._steps = 0
        self.sim_time = 0.0
        # the controller's state
        self.ctrl_state = "motoron" if cfg.motors_on else "motoroff"
        self.rapid_running = bool(cfg.rapid_running)
        self.vacuum_signal = signal_key(rig.rws.vacuum_signal)
        self.vacuum_active_value = int(rig.rws.vacuum_active_value)
        self.signals: dict[str, int] = {self.vacuum_signal: self.vacuum_active_value if cfg.vacuum_on
                                        else 1 - self.vacuum_active_value}
        #: the vacuum switch's input (``twin.seal_signal``), read-only, 1 while sealed
        self.seal_signal = signal_key(cfg.seal_signal) if cfg.seal_signal else None
        #: the twin's live faults (the Twin sets them); the robot applies the calibration ones
        self.faults: Any = None
        self._seal_blocked = False  # a seal-loss fault: no re-sealing until the vacuum is cycled
        # the scene
        self._seat = self._lip_on_pad()  # engaged at reset
        self.data.eq_active[self.ids.seal_eq] = bool(cfg.vacuum_on)
        self._nominal_seal_data = self.model.eq_data[self.ids.seal_eq].copy()
        self._update_seal_signal()
        self._robot_p = self.data.mocap_pos[self.ids.wrist_mocap].copy()
        self._robot_q = self.data.mocap_quat[self.ids.wrist_mocap].copy()
        self._target_p, self._target_q = self._robot_p.copy(), self._robot_q.copy()
        self._targets: deque[tuple[Array, Array]] = deque()
        self._raw_tool = self._read_tool_wrench()

    # ------------------------------------------------------------------ the controller's state
    @property
    def motors_on(self) -> bool:
        return self.ctrl_state == "motoron"

    @property
    def running(self) -> bool:
        """RAPID runs with the motors on: EGM moves the robot."""
        return self.rapid_running and self.motors_on

    @property
    def vacuum_on(self) -> bool:
        return self.signals.get(self.vacuum_signal) == self.vacuum_active_value

    def set_motors(self, on: bool) -> None:
        self.ctrl_state = "motoron" if on else "motoroff"

    def set_signal(self, key: str, value: int) -> None:
        """Write a digital output; the vacuum valve off releases the seal at once."""
        if key not in self.signals:
            raise KeyError(f"no signal {key!r}")
        if key == self.seal_signal:
            raise KeyError(f"signal {key!r} is an input (the vacuum switch): it cannot be written")
        self.signals[key] = int(value)
        if key == self.vacuum_signal and not self.vacuum_on:
            with self.lock:
                self.data.eq_active[self.ids.seal_eq] = False
                self._seal_blocked = False  # the vacuum cycled: the cup can seal again

    # ------------------------------------------------------------------ motion and physics
    def set_target(self, position: Array, quat: Array) -> None:
        """The latest EGM set-point (world frame); the robot reaches it ``robot_lag_cycles`` later."""
        with self.lock:
            self._target_p, self._target_q = np.asarray(position, dtype=np.float64), quat_normalize(quat)

    def cycle(self) -> tuple[Array, Array, Array, Array]:
        """One EGM cycle: move the robot and step the physics; (robot position, quat, target position, quat)."""
        with self.lock:
            new_p, new_q = self._advance()
            self._step_physics(new_p, new_q)
            return self._robot_p.copy(), self._robot_q.copy(), self._target_p.copy(), self._target_q.copy()

    def _advance(self) -> tuple[Array, Array]:
        """The robot's pose after this cycle: the lagged set-point within the speed limits."""
        cfg = self.config
        self._targets.append((self._target_p, self._target_q))
        while len(self._targets) > max(0, cfg.robot_lag_cycles) + 1:
            self._targets.popleft()
        goal_p, goal_q = self._targets[0]
        if not self.running:
            return self._robot_p, self._robot_q
        dp = goal_p - self._robot_p
        dr = quat_to_rotvec(quat_mul(goal_q if np.dot(goal_q, self._robot_q) >= 0 else -goal_q,
                                     self._robot_q * np.array([1.0, -1.0, -1.0, -1.0])))
        max_p, max_r = cfg.robot_max_speed * EGM_CYCLE, cfg.robot_max_angular_speed * EGM_CYCLE
        scale = min(1.0, max_p / max(np.linalg.norm(dp), 1e-12), max_r / max(np.linalg.norm(dr), 1e-12))
        return self._robot_p + scale * dp, quat_normalize(quat_mul(rotvec_to_quat(scale * dr), self._robot_q))

    def _apply_calibration_faults(self) -> None:
        """The one-shot calibration faults: a seal that lets go, a lip that slides on its seat; then cleared."""
        faults = self.faults
        if faults is None:
            return
        if faults.seal_loss:
            self.data.eq_active[self.ids.seal_eq] = False
            self._seal_blocked = True
            faults.update(seal_loss=False)
        slip = np.asarray(faults.cup_slip, dtype=np.float64)
        if slip.any():
            self.model.eq_data[self.ids.seal_eq, 3:6] += slip  # the weld's relative position: the lip moved
            faults.update(cup_slip=(0.0, 0.0, 0.0))

    def _update_seal_signal(self) -> None:
        if self.seal_signal is not None:
            self.signals[self.seal_signal] = int(self.sealed)

    def _step_physics(self, new_p: Array, new_q: Array) -> None:
        """One EGM cycle of physics, the wrist moving linearly from its pose to the new one."""
        m, d, ids = self.model, self.data, self.ids
        self._apply_calibration_faults()
        mocap = ids.wrist_mocap
        start_p, start_q = self._robot_p, self._robot_q
        moving = not (np.array_equal(new_p, start_p) and np.array_equal(new_q, start_q))
        for k in range(1, self._substeps + 1):
            if moving:
                s = k / self._substeps
                d.mocap_pos[mocap] = start_p + s * (new_p - start_p)
                d.mocap_quat[mocap] = quat_slerp(start_q, new_q, s)
            mujoco.mj_step(m, d)
            self._steps += 1
            self.sim_time += m.opt.timestep
            if self._steps % self._check_every == 0:
                self.sim.scene.check_seal()
        self._robot_p, self._robot_q = new_p.copy(), new_q.copy()
        if self.vacuum_on and not self.sealed and not self._seal_blocked:
            self._try_engage()
        self._update_seal_signal()
        self._raw_tool = self._read_tool_wrench()

    def _read_tool_wrench(self) -> Array:
        adr = self.ids.ft_sensor_adr
        return -self.data.sensordata[adr:adr + 6].copy()

    def _lip_on_pad(self) -> Pose:
        """The lip's pose relative to the pad."""
        d, ids = self.data, self.ids
        lip = Pose(d.xpos[ids.effector_body].copy(), matrix_to_quat(d.xmat[ids.effector_body].reshape(3, 3)))
        pad = Pose(d.xpos[ids.pad_body].copy(), matrix_to_quat(d.xmat[ids.pad_body].reshape(3, 3)))
        return pad.inverse() * lip

    def _try_engage(self) -> None:
        """Seal when the lip sits on its seat on the pad (the weld's engaged relative pose)."""
        rel = self._lip_on_pad()
        seat = self._seat
        if (np.linalg.norm(rel.position - seat.position) <= self.config.seal_engage_distance
                and quat_angle(rel.quat, seat.quat) < math.radians(5.0)):
            self.data.eq_active[self.ids.seal_eq] = True

    def reset_scene(self) -> None:
        """Put the block back flat on the table and the cup at rest, the wrist where it is."""
        with self.lock:
            self.model.eq_data[self.ids.seal_eq] = self._nominal_seal_data  # a slipped lip back on its seat
            self.sim.scene.place(wrist=False, engage=False)
            self._update_seal_signal()

    # ------------------------------------------------------------------ what the sensor and the tests see
    def tool_wrench(self) -> Array:
        """The raw wrench on the tool now (tool frame, SI, the cup's weight included), as the F/T sensor feels it."""
        with self.lock:
            return self._raw_tool.copy()

    def pose(self) -> tuple[Array, Array]:
        """The robot's wrist pose (world frame)."""
        with self.lock:
            return self._robot_p.copy(), self._robot_q.copy()

    @property
    def sealed(self) -> bool:
        return bool(self.data.eq_active[self.ids.seal_eq])

    def object_angle(self) -> float:
        with self.lock:
            return float(self.sim.object_angle())

    def wrist_pose_task(self) -> tuple[Array, Array]:
        """The wrist pose in the task frame (as the sim's observation has it)."""
        with self.lock:
            return self.sim.scene.wrist_pose_task()

    def true_wrench(self) -> Array:
        """The sim's noise-free compensated reading (what the observation should approximate)."""
        with self.lock:
            return self.sim.scene.ft_wrench()

    def noise_std(self) -> Array:
        """The simulated F/T noise (N, N m per axis), the perturbation's if it sets one."""
        return self.sim.scene.sensor.noise_std
