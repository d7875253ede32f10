"""The block-tilt task on a real rig, ``suction_gym/BlockTiltReal-v0``."""

from __future__ import annotations

import atexit
import contextlib
import math
import os
import signal
import sys
import threading
import time
import urllib.request
import warnings
import weakref
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from suction_gym.hardware.config import RealRigConfig, load_rig_config
from suction_gym.hardware.drivers import egm_pb
from suction_gym.hardware.drivers.egm import LEVEL_HOLD, LEVEL_NONE, LEVEL_RETREAT, EgmClient, EgmStatus
from suction_gym.hardware.drivers.netft import NetFTClient, describe_status, fetch_calibration
from suction_gym.hardware.drivers.rws import RwsClient, tls_context
from suction_gym.hardware.first_contact import check_rig_addresses
from suction_gym.hardware.geometry import (
    Pose,
    hemisphere,
    quat_angle,
    quat_mul,
    quat_normalize,
    quat_to_matrix,
    rotvec_to_quat,
)
from suction_gym.hardware.log import CallLog, DatagramLog
from suction_gym.hardware.real.safety import check_pose, limit_step, streaming_lag, wrench_level
from suction_gym.hardware.real.wrench_pipeline import WrenchPipeline
from suction_gym.spaces import OBS_SLICES, OBSERVATION_SIZE, action_space, checked_action, observation_space
from suction_gym.tasks import TOOL_DOWN_QUAT, Task, load_task_config, make_task

AngleEstimator = Callable[[NDArray[np.float64]], "float | None"]


class HardwareError(RuntimeError):
    """The rig could not be brought up (a driver failed or a device is in the wrong state)."""


class BlockTiltRealEnv(gym.Env):
    """The block-tilt task of ``suction_gym/BlockTilt-v0`` on an ABB robot with an ATI Net F/T.

    ## Description
    The same task, spaces and presets as the simulated env; the robot (an IRB 120 on
    RobotWare's EGM) moves the wrist, the Net F/T box measures the wrench, a digital
    output of the controller switches the vacuum. Drivers in ``suction_gym.hardware``:
    :mod:`~suction_gym.hardware.egm` (a worker process answering the 4 ms EGM cycle),
    :mod:`~suction_gym.hardware.netft` (RDT stream), :mod:`~suction_gym.hardware.rws`
    (controller state, RAPID, vacuum), :mod:`~suction_gym.hardware.wrench_pipeline`
    (sensor to tool frame, tool weight, bias, averaging) and
    :mod:`~suction_gym.hardware.safety`. The ``twin`` rig preset runs it against the
    loopback digital twin (``scripts/twin.py``).

    ## Action Space
    ``Box(-1, 1, (6,), float32)`` as in the simulation: the wrist's twist increment per
    step in the task frame, times the per-step bounds (5 mm, 0.1 rad). The increment is
    added to the last commanded pose and streamed, linearly, over ``motion_fraction`` of
    the control period; the step lasts the control period in real time. NaN or infinite
    actions raise ``ValueError`` before anything is sent.

    ## Observation Space
    Identical to the simulation's (15 values, ``suction_gym.OBS_SLICES``): measured wrist
    pose in the task frame (EGM feedback), the compensated F/T wrench in the tool frame
    (the cup's wrench on the robot, N and N m, mean of ``wrench.average_samples``),
    the reference of the next step and the phase.

    ## Rewards
    As in the simulation where it can be measured: tracking needs the block's angle,
    which comes from ``angle_estimator(obs)`` if given (else the term is 0); the force
    penalty uses the F/T force; slip and lift-off are not measured (0); a fault costs
    the failure penalty. ``info["object_angle"]`` is the estimate (NaN without one).

    ## Episode End
    Termination on a fault, ``info["fault"]`` (and ``info["failure"]``) naming it:
    ``egm_timeout``, ``ft_timeout`` (watchdogs), ``ft_status:...`` (status word),
    ``motors_off``, ``egm_not_running``, ``workspace: ...`` (a commanded pose outside the
    box or cone: not sent), ``egm:commanded_pose_unsafe`` / ``egm:measured_pose_unsafe``
    (the EGM worker's checks), ``wrench_hold`` / ``wrench_retreat``. The robot holds on
    every fault and backs off on ``wrench_retreat``. Truncation after
    ``max_episode_steps``. Stepping after a fault raises until ``reset()``.

    ## Starting State
    ``reset()`` connects on first use (motors on, RAPID started, F/T streaming, EGM
    running), then, unless the wrist is already at the start pose with the vacuum on:
    vacuum off, back off upwards, scene reset (``episode.reset_url`` or the operator),
    approach above the start pose, bias if commanded (``episode.bias_on_reset`` or
    ``reset(options={"bias": True})``; never otherwise), vacuum on, descend, settle.

    ## Arguments
    ``gymnasium.make("suction_gym/BlockTiltReal-v0", config=PATH_OR_NAME, **kwargs)``:

    | Parameter          | Default | Description                                                  |
    |--------------------|---------|--------------------------------------------------------------|
    | `config`           | "twin"  | rig preset name, YAML path, mapping, RealRigConfig           |
    | `task`, `finger_offset`, `tilt_direction`, `target_angle_deg`, `max_episode_steps` | rig's | as in the sim |
    | `angle_estimator`  | None    | `f(obs) -> angle (rad) or None`, e.g. an agent's estimator   |
    | `dry_run`          | rig's   | connect and observe, never move or switch anything           |
    | `log_dir`          | rig's   | replay logs (every datagram and RWS call) under this folder  |
    | `overrides`        | None    | nested mapping merged into the rig config                    |

    Clean shutdown on ``close()``, on an exception inside ``reset``/``step``, on SIGINT
    and at exit: hold, stop RAPID (as configured), vacuum as configured, RDT stop, EGM
    stop.

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": [], "render_fps": 20}

    def __init__(
        self,
        config: str | Path | RealRigConfig | Mapping[str, Any] = "twin",
        task: str | None = None,
        finger_offset: float | None = None,
        tilt_direction: str | None = None,
        target_angle_deg: float | None = None,
        max_episode_steps: int | None = None,
        angle_estimator: AngleEstimator | None = None,
        dry_run: bool | None = None,
        log_dir: str | Path | None = None,
        overrides: Mapping[str, Any] | None = None,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"the real env does not render (render_mode={render_mode!r})")
        rig = load_rig_config(config, overrides)
        check_rig_addresses(rig)  # a template's placeholders: refused before any socket opens
        self.rig = rig
        self.task_config = load_task_config(task or rig.task)
        self.task: Task = make_task(
            self.task_config,
            finger_offset if finger_offset is not None else rig.finger_offset,
            tilt_direction or rig.tilt_direction,
            target_angle_deg if target_angle_deg is not None else rig.target_angle_deg,
        )
        self.observation_space = observation_space()
        self.action_space = action_space()
        self.max_episode_steps = int(max_episode_steps or rig.max_episode_steps or self.task.max_episode_steps)
        self.angle_estimator = angle_estimator
        self.dry_run = bool(rig.dry_run if dry_run is None else dry_run)
        self.safety = rig.safety
        self.episode_config = rig.episode
        lag = streaming_lag(self.safety, self.task.control_period * self.episode_config.motion_fraction)
        if lag is not None:
            warnings.warn(f"{rig.name}: {lag}; large actions will lag behind the simulation's", stacklevel=2)
        root = log_dir if log_dir is not None else rig.log_dir
        self.log_folder: Path | None = None
        if root is not None:
            stamp = time.strftime("%Y%m%d-%H%M%S")
            self.log_folder = Path(root) / f"{rig.name}_{stamp}_{os.getpid()}_{id(self) & 0xFFFF:04x}"
        folder = self.log_folder
        self._rws_log = CallLog(folder / "rws.jsonl" if folder else None)
        self._rdt_log = DatagramLog(folder / "rdt.bin" if folder else None)
        self.rws = RwsClient(rig.rws, self._rws_log)
        self.netft = NetFTClient(rig.netft.host, rig.netft.rdt_port, rig.netft.calibration(),
                                 buffer_size=rig.netft.buffer_size, log=self._rdt_log,
                                 local_host=rig.netft.local_host)
        self.pipeline = WrenchPipeline(rig.wrench)
        self.egm = EgmClient(rig.egm, rig.safety, Pose.from_values(rig.egm_from_task),
                             log_path=folder / "egm.bin" if folder else None, dry_run=self.dry_run)
        self._shut_down = False
        self._connected = False
        self._needs_reset = True
        self._step_count = 0
        self._fault: str | None = None
        self._cmd_p = np.asarray(self.task.initial_wrist_position, dtype=np.float64).copy()
        self._cmd_q = np.asarray(self.task.initial_wrist_quat, dtype=np.float64).copy()
        self._last_obs = np.zeros(OBSERVATION_SIZE)
        self._estimate: float | None = None
        self._wrench_checks = True
        self._fault_wrench: NDArray[np.float64] | None = None  # the compensated wrench of the env's last wrench fault
        self._watch_quat = np.asarray(self.task.initial_wrist_quat, dtype=np.float64).copy()  # for the F/T thread
        self._ft_records = 0
        self._ft_level = LEVEL_NONE
        self._ft_faults_seen = 0  # faulty F/T records before this episode
        self.netft.on_record = self._on_ft_record
        self.shutdown_reason: str | None = None
        try:
            self.egm.start()
        except BaseException:
            self.netft.close()
            raise
        if rig.episode.sigint_handler:
            _SIGINT.add(self)
        self._atexit = _atexit_closer(weakref.ref(self))
        atexit.register(self._atexit)

    # ------------------------------------------------------------------ properties
    @property
    def egm_address(self) -> tuple[str, int]:
        """The local address the controller's EGM must send to."""
        return self.egm.address

    @property
    def fault(self) -> str | None:
        return self._fault

    # ------------------------------------------------------------------ connection
    def _connect(self) -> None:
        """Bring the rig up (again): motors, RAPID, F/T stream, EGM stream; each only if needed."""
        ep, rws, netft = self.episode_config, self.rws, self.netft
        status = self.egm.status()
        if not (status.running and status.age < self.safety.egm_timeout):
            state = rws.controller_state()
            if state != "motoron" and ep.motors_on and not self.dry_run:
                rws.set_motors(True)
                state = rws.controller_state()
            if state != "motoron":
                raise HardwareError(f"controller state is {state!r}, not 'motoron' (AUTO mode? stops reset?)")
            if ep.start_rapid and not self.dry_run and rws.rapid_state() != "running":
                rws.start_rapid()
        if netft.calibration is None:
            cfg = self.rig.netft
            netft.calibration = fetch_calibration(cfg.host, cfg.http_port, cfg.http_timeout, self._rws_log)
        if not netft.streaming or netft.healthy_age() > self.safety.ft_timeout:
            netft.start_streaming()
            if not netft.wait_samples(1, self.rig.netft.start_timeout):
                raise HardwareError(f"no healthy F/T record from {self.rig.netft.host}:{self.rig.netft.rdt_port} "
                                    f"within {self.rig.netft.start_timeout} s (stats {netft.stats.as_dict()})")
        status = self.egm.wait(lambda s: s.running and s.age < self.safety.egm_timeout, ep.egm_start_timeout)
        if status is None:
            s = self.egm.status()
            raise HardwareError(f"EGM did not come up on {self.egm_address} within {ep.egm_start_timeout} s "
                                f"(received {s.received}, the last {s.age:.3f} s ago, motors {s.motor_state}, "
                                f"EGM state {s.mci_state}, foreign {s.foreign}, late {s.late}); is the "
                                "controller sending to this address and the EGM RAPID program running?")
        self._connected = True

    def _vacuum(self, on: bool) -> None:
        if self.episode_config.use_vacuum and not self.dry_run:
            self.rws.set_vacuum(on)

    def _reset_scene(self) -> None:
        ep = self.episode_config
        if ep.reset_url:
            start = time.monotonic()
            request = urllib.request.Request(ep.reset_url, data=b"", method="POST")
            context = tls_context(self.rig.rws) if ep.reset_url.startswith("https") else None
            with urllib.request.urlopen(request, timeout=self.rig.rws.timeout, context=context) as response:  # noqa: S310
                status = response.status
            self._rws_log.write({"method": "POST", "url": ep.reset_url, "status": status,
                                 "elapsed": time.monotonic() - start})
        elif ep.operator_prompt and not self.dry_run:  # a dry run moves nothing: nothing to place
            if not _stdin_is_a_terminal():
                raise HardwareError("episode.operator_prompt is on but there is no terminal to ask the operator on "
                                    "(stdin is not a tty): run from a terminal, or set episode.operator_prompt: false "
                                    "and place the block by other means (episode.reset_url)")
            input("Place the block flat at its start position, then press Enter: ")

    # ------------------------------------------------------------------ motion and monitoring
    def _on_ft_record(self, record: Any, wrench: NDArray[np.float64], t: float) -> None:
        """On the F/T thread, every record: the stream's health and the wrench's level to the EGM worker.

        The worker holds on them by itself every cycle, so they hold between steps too (the
        agent thinking, the main thread hung). The level is recomputed every fourth record
        (4 ms at 1 kHz), at the last observed tool orientation.
        """
        self._ft_records += 1
        if self._ft_records % 4 == 0 or record.status != 0:
            samples, _ = self.netft.latest(self.pipeline.config.average_samples)
            if len(samples):
                level = wrench_level(self.safety, self.pipeline.wrench(samples, self._watch_quat))
                self._ft_level = {None: LEVEL_NONE, "hold": LEVEL_HOLD, "retreat": LEVEL_RETREAT}[level]
        stats = self.netft.stats
        self.egm.report_ft(self.netft.last_healthy_time, stats.faults, stats.last_fault_status, self._ft_level)

    def _arm(self, wrench: bool) -> None:
        """What the EGM worker holds on between the env's checks: the F/T stream always, the wrench if asked."""
        self.egm.watch(ft=True, wrench=wrench)

    #: worker faults that are the env's own checks made in the worker, named as the env names them
    _WORKER_CHECKS = ("ft_timeout", "wrench_hold", "wrench_retreat", "command_timeout")

    def _check(self, now: float, status: EgmStatus | None = None) -> str | None:
        """The first safety fault at this instant, or None."""
        self.egm.beat()
        st = status or self.egm.status()
        if st.fault == "ft_status":
            return f"ft_status:{describe_status(st.ft_status)}"
        if st.fault in self._WORKER_CHECKS:
            return st.fault
        if st.fault:
            return f"egm:{st.fault}"
        if st.age > self.safety.egm_timeout:
            return "egm_timeout"
        if st.motor_state != egm_pb.MOTORS_ON:
            return "motors_off"
        if st.mci_state != egm_pb.MCI_RUNNING:
            return "egm_not_running"
        stats = self.netft.stats
        if stats.faults > self._ft_faults_seen:  # any faulty record since the reset, not only the last one
            return f"ft_status:{describe_status(stats.last_fault_status)}"
        if self.netft.healthy_age(now) > self.safety.ft_timeout:
            # this process may have been the late one (a GC pause, the scheduler): let the receive
            # thread drain what the kernel buffered before calling the stream dead
            time.sleep(0.003)
            if self.netft.healthy_age() > self.safety.ft_timeout:
                return "ft_timeout"
        if self._wrench_checks:
            samples, _ = self.netft.latest(self.pipeline.config.average_samples)
            if len(samples):
                wrench = self.pipeline.wrench(samples, st.quat)
                level = wrench_level(self.safety, wrench)
                if level is not None:
                    self._fault_wrench = wrench
                    return f"wrench_{level}"
        return None

    def _monitor(self, until: float) -> str | None:
        """Run the safety checks until ``until`` (monotonic); on a fault act on it and return it."""
        poll = self.episode_config.poll_interval
        while True:
            now = time.monotonic()
            fault = self._check(now)
            if fault is not None:
                return self._on_fault(fault)
            if now >= until:
                return None
            time.sleep(min(poll, max(0.0, until - now)))

    def _on_fault(self, fault: str) -> str:
        """Hold; after a wrench hold keep watching, and back off along the tool's -z on a retreat.

        Returns the fault, escalated to ``wrench_retreat`` if the wrench passes the retreat
        level while the robot holds.
        """
        self.egm.hold()
        st = self.egm.status()
        self._cmd_p, self._cmd_q = st.commanded_position, st.commanded_quat
        if fault == "wrench_hold":
            deadline = time.monotonic() + self.safety.hold_observe_time
            while time.monotonic() < deadline:
                samples, _ = self.netft.latest(self.pipeline.config.average_samples)
                if len(samples) and wrench_level(self.safety, self.pipeline.wrench(samples, st.quat)) == "retreat":
                    fault = "wrench_retreat"
                    break
                time.sleep(self.episode_config.poll_interval)
        if fault == "wrench_retreat" and not self.dry_run:
            self._retreat()
        return fault

    def _retreat(self) -> None:
        """Release the vacuum and back off ``retreat_distance`` along the tool's -z, then hold.

        The worker's wrench watch is off for the way back (the wrench that sent the robot back
        is still there) and its latched fault cleared; the F/T watch stays on.
        """
        with contextlib.suppress(Exception):
            self._vacuum(False)
        self._arm(wrench=False)
        clear = self.egm.clear_fault()
        if self.egm.wait(lambda s: s.cleared >= clear, self.safety.egm_timeout) is None:
            self.egm.hold()
            return
        tool_z = quat_to_matrix(self._cmd_q)[:, 2]
        goal = np.clip(self._cmd_p - self.safety.retreat_distance * tool_z, self.safety.workspace_min,
                       self.safety.workspace_max)
        duration = self.safety.retreat_distance / self.safety.retreat_speed
        self.egm.move(self._cmd_p, self._cmd_q, goal, self._cmd_q, duration)
        self._cmd_p = goal
        deadline = time.monotonic() + duration + 0.1
        while time.monotonic() < deadline:
            self.egm.beat()
            st = self.egm.status()
            if st.age > self.safety.egm_timeout or st.fault:
                self.egm.hold()
                return
            time.sleep(self.episode_config.poll_interval)
        self.egm.hold()

    #: times a reset motion that an EGM gap cancelled is sent again before the reset fails
    RESET_MOTION_RETRIES = 2

    def _move_to(self, position: NDArray[np.float64], quat: NDArray[np.float64], speed: float,
                 angular_speed: float = 0.5) -> str | None:
        """A reset motion from the commanded pose at limited speed; returns a fault or None."""
        reason = check_pose(self.safety, position, quat)
        if reason is not None:
            fault = f"workspace: {reason}"
            return self._on_fault(fault)
        for _ in range(1 + self.RESET_MOTION_RETRIES):
            distance = float(np.linalg.norm(position - self._cmd_p))
            angle = quat_angle(quat, self._cmd_q)
            duration = max(distance / speed, angle / angular_speed, 0.02)
            motion = self.egm.move(self._cmd_p, self._cmd_q, position, quat, duration)
            self._cmd_p, self._cmd_q = np.asarray(position, dtype=np.float64).copy(), quat_normalize(quat)
            fault = self._monitor(time.monotonic() + duration + 0.05)
            st = self.egm.status()
            if fault is not None or st.lost_motion != motion:
                return fault
            # an EGM gap cancelled it (the worker restarted from the measured pose): go again from there
            self._cmd_p, self._cmd_q = st.commanded_position, st.commanded_quat
        return self._on_fault(f"egm_motion_lost: a reset motion was cancelled by EGM gaps "
                              f"{1 + self.RESET_MOTION_RETRIES} times")

    def _wrench_detail(self, fault: str) -> str:
        """For a wrench fault, the wrench that caused it against the levels it passed; else nothing."""
        if not fault.startswith("wrench_") or self._fault_wrench is None:
            return ""
        w, sc = self._fault_wrench, self.safety
        return (f": |F| {np.linalg.norm(w[:3]):.1f} N, |T| {np.linalg.norm(w[3:]):.3f} N m (hold {sc.force_hold:g} N, "
                f"{sc.torque_hold:g} N m; retreat {sc.force_retreat:g} N, {sc.torque_retreat:g} N m)")

    def _settle(self, duration: float) -> str | None:
        self.egm.hold()
        return self._monitor(time.monotonic() + duration)

    # ------------------------------------------------------------------ bias
    def bias(self) -> NDArray[np.float64]:
        """Bias the F/T now (the tool must be free): host average or the box's software bias."""
        cfg = self.pipeline.config
        quat = self.egm.status().quat
        if cfg.bias_mode == "box" and not self.dry_run:
            self.netft.set_software_bias()
            time.sleep(0.02)  # the box applies it within a few records
            self.netft.wait_samples(cfg.average_samples, 1.0)
            return self.pipeline.bias_after_box_zeroing(quat)
        start = time.monotonic()
        if not self.netft.wait_samples(cfg.bias_samples, max(1.0, 5.0 * cfg.bias_samples / 1000.0)):
            raise HardwareError("not enough F/T samples to bias")
        samples, _ = self.netft.latest(cfg.bias_samples, since=start)
        return self.pipeline.bias_from(samples, quat)

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Bring the rig to the start pose (see the class docstring); ``options={"bias": True}`` biases."""
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"bias"})
        if unknown:
            raise ValueError(f"reset options: unknown key(s) {unknown}; known: ['bias']")
        self._ensure_open()
        try:
            return self._reset(bool(options.get("bias", self.episode_config.bias_on_reset)))
        except BaseException as error:
            self._shutdown(f"exception in reset: {error!r}")
            raise

    def _reset(self, bias: bool) -> tuple[NDArray[np.float64], dict[str, Any]]:
        self.egm.watch(ft=False, wrench=False)  # the reset runs its own checks; the worker's come on at its end
        self._connect()
        # the faults of the last episode go; a new healthy record first, so that every record before it
        # (a faulty one still in flight included) was counted before the worker takes its baseline
        self.netft.wait_samples(1, self.rig.netft.start_timeout)
        self._ft_faults_seen = self.netft.stats.faults
        clear = self.egm.clear_fault()
        if self.egm.wait(lambda s: s.cleared >= clear, self.episode_config.egm_start_timeout) is None:
            raise HardwareError(f"the EGM worker did not clear its fault {self.egm.status().fault!r} within "
                                f"{self.episode_config.egm_start_timeout} s")
        self._fault = None
        self._fault_wrench = None
        self._step_count = 0
        ep = self.episode_config
        st = self.egm.status()
        self._cmd_p, self._cmd_q = st.commanded_position, st.commanded_quat
        start_p = np.asarray(self.task.initial_wrist_position, dtype=np.float64)
        start_q = np.asarray(self.task.initial_wrist_quat, dtype=np.float64)
        above_p = start_p + np.array([0.0, 0.0, ep.approach_height])
        at_start = (np.linalg.norm(st.position - start_p) < 1e-3 and quat_angle(st.quat, start_q) < math.radians(1.0)
                    and (not ep.use_vacuum or self.dry_run or self.rws.vacuum()))
        fault = None
        self._wrench_checks = False  # reset motions with the cup free or sealing: watchdogs only
        try:
            if not at_start or (bias and ep.approach_height > 0):
                self._vacuum(False)
                up = np.clip(self._cmd_p + np.array([0.0, 0.0, ep.approach_height]), self.safety.workspace_min,
                             self.safety.workspace_max)  # from the box's edge too: the way up stays inside
                fault = self._move_to(up, self._cmd_q, ep.approach_speed)
                if fault is None:
                    self._reset_scene()
                    fault = self._move_to(above_p, start_q, ep.approach_speed)
                if fault is None and bias:
                    fault = self._settle(0.1)
                    if fault is None:
                        self.bias()
                if fault is None:
                    self._vacuum(True)
                    fault = self._move_to(start_p, start_q, ep.approach_speed)
            elif bias:
                self.bias()
            if fault is None:
                self._wrench_checks = True
                fault = self._settle(ep.settle_time)
        finally:
            self._wrench_checks = True
        if fault is not None:
            st = self.egm.status()
            raise HardwareError(f"reset failed: {fault}{self._wrench_detail(fault)} (EGM age {st.age:.3f} s, "
                                f"{st.counters()}; F/T age {self.netft.healthy_age():.3f} s, "
                                f"{self.netft.stats.as_dict()})")
        st = self.egm.status()
        self._cmd_p, self._cmd_q = st.commanded_position, st.commanded_quat
        obs = self._observe(st)
        self._arm(wrench=True)  # from here on the worker holds by itself, between steps too
        if hasattr(self.angle_estimator, "reset"):
            self.angle_estimator.reset()  # type: ignore[union-attr]
        self._estimate = self._estimate_angle(obs)
        self._needs_reset = False
        return obs, self._info(obs, None, False)

    def step(self, action: NDArray[np.floating]) -> tuple[NDArray[np.float64], float, bool, bool, dict[str, Any]]:
        """Stream the scaled twist increment over one control period, then observe."""
        action = checked_action(action)
        self._ensure_open()
        if self._needs_reset:
            raise RuntimeError("call reset() first: the episode has not started or has ended"
                               + (f" with fault {self._fault!r}" if self._fault else ""))
        try:
            return self._step(np.clip(action, -1.0, 1.0))
        except BaseException as error:
            self._shutdown(f"exception in step: {error!r}")
            raise

    def _step(self, action: NDArray[np.float64]) -> tuple[NDArray[np.float64], float, bool, bool, dict[str, Any]]:
        t0 = time.monotonic()
        period = self.task.control_period
        twist = action * self.task.action_scale
        dp, dr, clamped = limit_step(self.safety, twist[:3], twist[3:])
        motion_lost = False
        st: EgmStatus | None = None  # the worker's state after the motion, observed as is
        goal_p = self._cmd_p + dp
        goal_q = quat_normalize(quat_mul(rotvec_to_quat(dr), self._cmd_q))
        reason = check_pose(self.safety, goal_p, goal_q)
        if reason is not None:
            fault: str | None = self._on_fault(f"workspace: {reason}")
        else:
            fault = self._check(t0)
            if fault is not None:
                fault = self._on_fault(fault)
            else:
                motion = self.egm.move(self._cmd_p, self._cmd_q, goal_p, goal_q,
                                       period * self.episode_config.motion_fraction)
                self._cmd_p, self._cmd_q = goal_p, goal_q
                fault = self._monitor(t0 + period)
                st = self.egm.status()
                if fault is None and st.lost_motion == motion:
                    # an EGM gap longer than resync_after cancelled it: the robot stayed where the worker
                    # restarted from; the next step goes on from there, not from the goal never reached
                    self._cmd_p, self._cmd_q = st.commanded_position, st.commanded_quat
                    motion_lost = True
        self._step_count += 1
        obs = self._observe(st)
        self._estimate = self._estimate_angle(obs)
        self._fault = fault
        terminated = fault is not None
        truncated = self._step_count >= self.max_episode_steps and not terminated
        if terminated or truncated:
            self._needs_reset = True
        info = self._info(obs, fault, clamped, motion_lost)
        reward, terms = self._reward(obs, info)
        info["reward_terms"] = terms
        info["step_time"] = time.monotonic() - t0
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        """Shut the rig down cleanly (idempotent)."""
        self._shutdown("close")
        super().close()

    # ------------------------------------------------------------------ observation, info, reward
    def _observe(self, status: EgmStatus | None = None) -> NDArray[np.float64]:
        st = status or self.egm.status()
        quat = hemisphere(st.quat, TOOL_DOWN_QUAT)
        self._watch_quat = quat
        samples, _ = self.netft.latest(self.pipeline.config.average_samples)
        wrench = self.pipeline.wrench(samples, quat) if len(samples) else np.full(6, np.nan)
        obs = np.empty(OBSERVATION_SIZE)
        obs[OBS_SLICES["wrist_pos"]] = st.position
        obs[OBS_SLICES["wrist_quat"]] = quat
        obs[OBS_SLICES["wrench"]] = wrench
        obs[OBS_SLICES["reference"]] = self.task.reference_angle(self._step_count + 1)
        obs[OBS_SLICES["phase"]] = self._step_count / self.max_episode_steps
        self._last_obs = obs
        return obs

    def _estimate_angle(self, obs: NDArray[np.float64]) -> float | None:
        if self.angle_estimator is None:
            return None
        value = self.angle_estimator(obs.copy())
        return None if value is None else float(value)

    def _contact_wrench(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """The cup's wrench on the block at the lip, contact frame, from the tool-frame reading (cup at rest)."""
        w = obs[OBS_SLICES["wrench"]]
        # contact frame = tool frame axes (task.contact_rotation: z into the object); the cup pushes the block
        # with minus what it exerts on the robot, moved from the tool origin to the lip
        lever = np.array([0.0, 0.0, self.task.contact_to_tool_distance])
        force = -w[:3]
        torque = -w[3:] - np.cross(lever, force)
        return np.concatenate([force, torque])

    def _info(self, obs: NDArray[np.float64], fault: str | None, clamped: bool,
              motion_lost: bool = False) -> dict[str, Any]:
        angle = self._estimate if self._estimate is not None else math.nan
        reference_done = self._step_count >= len(self.task.reference_angles)
        success = (reference_done and fault is None and self._estimate is not None
                   and abs(angle - self.task.target_angle)
                   <= math.radians(self.task_config.failure.success_tolerance_deg))
        st = self.egm.status()
        return {
            "object_angle": angle,
            "angle_source": "estimator" if self._estimate is not None else "none",
            "target_angle": self.task.target_angle,
            "reference_angle": self.task.reference_angle(self._step_count),
            "fault": fault,
            "failure": fault,
            "is_success": bool(success),
            "step": self._step_count,
            "seal_wrench": self._contact_wrench(obs),
            "edge_normal_forces": np.full(2, np.nan),
            "seal_margin": math.nan,
            "edge_slip": math.nan,
            "edge_lift": math.nan,
            "sealed": None,
            "commanded_position": self._cmd_p.copy(),
            "commanded_quat": self._cmd_q.copy(),
            "step_clamped": clamped,
            "motion_lost": motion_lost,
            "dry_run": self.dry_run,
            "egm": st.counters() | {"max_proc_time": st.max_proc_time},
            "netft": self.netft.stats.as_dict(),
        }

    def _reward(self, obs: NDArray[np.float64], info: dict[str, Any]) -> tuple[float, dict[str, float]]:
        weights = self.task_config.reward
        tracking = 0.0
        if self._estimate is not None:
            error = (self._estimate - info["reference_angle"]) / math.radians(weights.tracking_scale_deg)
            tracking = math.exp(-error * error)
        force = float(np.linalg.norm(obs[OBS_SLICES["force"]]))
        if not math.isfinite(force):
            force = 0.0
        terms = {
            "tracking": tracking,
            "force": -weights.force_weight * max(0.0, force - weights.max_contact_force) / weights.max_contact_force,
            "slip": 0.0,
            "liftoff": 0.0,
            "failure": -weights.failure_penalty if info["fault"] is not None else 0.0,
        }
        return sum(terms.values()), terms

    # ------------------------------------------------------------------ shutdown
    def _ensure_open(self) -> None:
        if self._shut_down:
            raise RuntimeError(f"the real env was shut down ({self.shutdown_reason}); make a new one")

    def _shutdown(self, reason: str) -> None:
        """Hold, stop RAPID, vacuum as configured, RDT stop, EGM stop; every step tried."""
        if self._shut_down:
            return
        self._shut_down = True
        self.shutdown_reason = reason
        ep = self.episode_config
        with contextlib.suppress(Exception):
            self.egm.hold()
        if self._connected and not self.dry_run:
            if ep.use_vacuum and ep.vacuum_on_close != "keep":
                with contextlib.suppress(Exception):
                    self.rws.set_vacuum(ep.vacuum_on_close == "on")
            if ep.stop_rapid_on_close:
                with contextlib.suppress(Exception):
                    self.rws.stop_rapid()
        with contextlib.suppress(Exception):
            self.netft.close()
        with contextlib.suppress(Exception):
            self.egm.stop()
        with contextlib.suppress(Exception):
            self.rws.close()
        self._rws_log.write({"event": "shutdown", "reason": reason})
        self._rws_log.close()
        self._rdt_log.close()
        with contextlib.suppress(Exception):
            _SIGINT.discard(self)
        with contextlib.suppress(Exception):
            atexit.unregister(self._atexit)

    def __del__(self, _finalizing: Callable[[], bool] = sys.is_finalizing) -> None:
        # at interpreter exit the atexit hook has shut the rig down already, and module globals may be gone
        if getattr(self, "shutdown_reason", None) is not None or _finalizing():
            return
        try:
            self._shutdown("garbage collected")
        except Exception:  # noqa: BLE001, S110  (nothing left to tell: the env is being collected)
            pass


class _SigintEnvs:
    """One SIGINT handler for every live env: Ctrl-C shuts them all down, then does what it did before.

    Installed with the first env (from the main thread), put back as it was when the last one
    closes, whatever order they close in; a handler someone installed after it is left alone.
    """

    def __init__(self) -> None:
        self._envs: weakref.WeakSet[BlockTiltRealEnv] = weakref.WeakSet()
        self._previous: Any = None
        self._installed = False
        self._lock = threading.Lock()

    def add(self, env: BlockTiltRealEnv) -> None:
        with self._lock:
            if not self._installed:
                if threading.current_thread() is not threading.main_thread():
                    return  # signal handlers live in the main thread only
                self._previous = signal.getsignal(signal.SIGINT)
                signal.signal(signal.SIGINT, self._on_sigint)
                self._installed = True
            self._envs.add(env)

    def discard(self, env: BlockTiltRealEnv) -> None:
        with self._lock:
            self._envs.discard(env)
            if self._installed and not len(self._envs) and threading.current_thread() is threading.main_thread():
                if signal.getsignal(signal.SIGINT) == self._on_sigint:
                    signal.signal(signal.SIGINT, self._previous)
                self._installed, self._previous = False, None

    def __len__(self) -> int:
        return len(self._envs)

    @property
    def installed(self) -> bool:
        return self._installed

    def _on_sigint(self, signum: int, frame: Any) -> None:
        previous = self._previous
        for env in list(self._envs):
            with contextlib.suppress(Exception):
                env._shutdown("SIGINT")
        if callable(previous) and previous is not signal.default_int_handler:
            previous(signum, frame)
        else:
            raise KeyboardInterrupt


_SIGINT = _SigintEnvs()


def _stdin_is_a_terminal() -> bool:
    try:
        return bool(sys.stdin is not None and sys.stdin.isatty())
    except (AttributeError, OSError, ValueError):  # a replaced or closed stdin
        return False


def _atexit_closer(ref: weakref.ReferenceType[BlockTiltRealEnv]) -> Callable[[], None]:
    def close() -> None:
        env = ref()
        if env is not None:
            env._shutdown("interpreter exit")

    return close
