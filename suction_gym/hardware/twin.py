"""A loopback digital twin of the rig: Net F/T box, EGM controller and RWS server on a MuJoCo scene.

Each fake speaks the real protocol on 127.0.0.1, so the real env's drivers run
unchanged against it:

- the **EGM controller** sends an ``EgmRobot`` every 4 ms to the client's address
  (while RAPID runs) and moves the robot towards the latest ``EgmSensor`` set-point
  after ``robot_lag_cycles``, within a speed limit, while motors are on;
- the **Net F/T box** answers RDT requests on UDP (start, stop, software bias) and
  streams 36-byte records at ``rdt_rate`` to the requester, and serves
  ``/netftapi2.xml`` on HTTP; the wrench is the simulation's raw F/T reading (the
  cup's weight included), in the sensor frame, with the preset's noise and the box's
  offset, in counts;
- the **RWS server** answers RobotWare 6 (HTTP, Digest) or 7 (HTTPS, Basic) calls:
  controller state, motors, RAPID start and stop, and digital signals; the vacuum
  signal switches the seal (off releases it; on seals once the lip is on its seat).

The scene is ``gymnasium.make("suction_gym/BlockTilt-v0")``'s unwrapped model: the
twin sets its mocap wrist from the robot's pose and steps its physics in real time.
Faults (``TwinFaults``, changeable while running): packet loss, reordering, delay,
silence and garbage on either stream, status bits, authentication failure, slow RWS.
Ground truth and control for tests and scripts: methods here, and the twin-only HTTP
endpoints ``/twin/state``, ``/twin/stats``, ``/twin/faults``, ``/twin/reset-scene`` and
``/twin/egm-client`` on the RWS server.
"""

from __future__ import annotations

import base64
import contextlib
import dataclasses
import heapq
import json
import math
import os
import secrets
import select
import socket
import ssl
import subprocess
import tempfile
import threading
import time
import urllib.parse
from collections import deque
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from suction_gym.hardware import egm_pb
from suction_gym.hardware.config import RigConfig, TwinConfig, TwinFaultConfig
from suction_gym.hardware.egm import EGM_CYCLE, _set_realtime, decode_sensor, encode_robot, without_main_module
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
from suction_gym.hardware.log import EGM, RDT, RX, TX, DatagramLog
from suction_gym.hardware.netft import (
    CMD_SET_SOFTWARE_BIAS,
    CMD_START_BUFFERED,
    CMD_START_REALTIME,
    CMD_STOP,
    MalformedDatagram,
    NetFTCalibration,
    RdtRecord,
    parse_request,
)
from suction_gym.hardware.netutil import enable_rx_timestamps, recv_timestamped
from suction_gym.hardware.rws import DIGEST_REALM, RW6_DEFAULT_USER, RW7_DEFAULT_USER, digest_response


@dataclasses.dataclass
class TwinFaults:
    """The twin's live fault switches (see :class:`~suction_gym.hardware.config.TwinFaultConfig`)."""

    egm_loss: float = 0.0
    egm_reorder: float = 0.0
    egm_delay: float = 0.0
    egm_silence: bool = False
    egm_garbage: float = 0.0
    rdt_loss: float = 0.0
    rdt_reorder: float = 0.0
    rdt_delay: float = 0.0
    rdt_silence: bool = False
    rdt_garbage: float = 0.0
    rdt_status: int = 0
    rws_auth_failure: bool = False
    rws_delay: float = 0.0
    wrench_offset: tuple[float, ...] = (0.0,) * 6
    feedback_offset: tuple[float, ...] = (0.0, 0.0, 0.0)

    @staticmethod
    def from_config(config: TwinFaultConfig) -> TwinFaults:
        return TwinFaults(**dataclasses.asdict(config))

    def update(self, **values: Any) -> None:
        """Set faults by name (unknown names refused)."""
        known = {f.name: f for f in dataclasses.fields(self)}
        for name, value in values.items():
            if name not in known:
                raise KeyError(f"unknown twin fault {name!r}; known: {sorted(known)}")
            current = getattr(self, name)
            if isinstance(current, bool):
                value = value if isinstance(value, bool) else str(value).lower() in ("1", "true", "yes", "on")
            elif isinstance(current, int):
                value = int(value, 0) if isinstance(value, str) else int(value)
            elif isinstance(current, float):
                value = float(value)
            elif isinstance(current, tuple):
                value = tuple(float(v) for v in (json.loads(value) if isinstance(value, str) else value))
            setattr(self, name, value)


class _DelayLine:
    """Datagrams to send later (delay and reordering faults), in send-time order."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, bytes, tuple[str, int]]] = []
        self._count = 0
        self.held: tuple[bytes, tuple[str, int]] | None = None  # one datagram held back to swap order

    def push(self, due: float, data: bytes, address: tuple[str, int]) -> None:
        self._count += 1
        heapq.heappush(self._heap, (due, self._count, data, address))

    def due(self, now: float) -> list[tuple[bytes, tuple[str, int]]]:
        out = []
        while self._heap and self._heap[0][0] <= now:
            _, _, data, address = heapq.heappop(self._heap)
            out.append((data, address))
        return out

    def next_time(self) -> float:
        return self._heap[0][0] if self._heap else math.inf


def _self_signed_certificate(folder: Path) -> tuple[str, str]:
    """A self-signed certificate for 127.0.0.1 / localhost, made with the openssl command."""
    cert, key = folder / "twin_cert.pem", folder / "twin_key.pem"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=127.0.0.1",
         "-addext", "subjectAltName=IP:127.0.0.1,DNS:localhost", "-keyout", str(key), "-out", str(cert)],
        check=True, capture_output=True, timeout=60)
    return str(cert), str(key)


class Twin:
    """The digital twin (see the module docstring).

    Args:
        rig: the rig config whose addresses the twin serves (``rig.twin`` configures it).
        log_dir: folder for the twin's own datagram logs (None: no logs).
    """

    def __init__(self, rig: RigConfig, log_dir: str | Path | None = None) -> None:
        self.rig = rig
        self.config: TwinConfig = rig.twin
        cfg = self.config
        self.faults = TwinFaults.from_config(cfg.faults)
        self.rng = np.random.default_rng(cfg.seed)
        self._fault_rng = np.random.default_rng(cfg.seed + 1)
        env = gym.make("suction_gym/BlockTilt-v0", task=rig.task, finger_offset=rig.finger_offset,
                       tilt_direction=rig.tilt_direction, target_angle_deg=rig.target_angle_deg,
                       perturbation=cfg.perturbation or None)
        self.sim: Any = env.unwrapped
        self.sim.reset(seed=cfg.seed)
        self.model, self.data, self.ids = self.sim.model, self.sim.data, self.sim.ids
        self.task = self.sim.task
        if cfg.egm_from_world is not None:
            self.egm_from_world = Pose.from_values(cfg.egm_from_world)
        else:  # the rig's belief is the truth: egm_from_world = egm_from_task * task_from_world
            world_from_task = Pose(np.zeros(3), matrix_to_quat(self.task.world_from_task))
            self.egm_from_world = Pose.from_values(rig.egm_from_task) * world_from_task.inverse()
        self._world_from_egm = self.egm_from_world.inverse()
        sensor = Pose.from_values(cfg.sensor_in_tool if cfg.sensor_in_tool is not None
                                  else rig.wrench.sensor_in_tool)
        self._sensor_R, self._sensor_p = sensor.rotation, sensor.position
        self._sensor_offset = np.asarray(cfg.sensor_offset, dtype=np.float64)
        self.calibration = NetFTCalibration(cfg.counts_per_force, cfg.counts_per_torque, cfg.force_unit,
                                            cfg.torque_unit)
        sensor_cfg = self.sim.config.sensor
        self._noise_std = np.array([sensor_cfg.force_noise_std] * 3 + [sensor_cfg.torque_noise_std] * 3)
        p = self.sim.perturbation
        if p.ft_noise_std is not None:
            self._noise_std = np.repeat(np.asarray(p.ft_noise_std, dtype=np.float64), 3)
        self._substeps = max(1, int(round(EGM_CYCLE / self.model.opt.timestep)))
        self._check_every = max(1, self.sim.config.control.seal_check_every)
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        # controller state
        self.ctrl_state = "motoron" if cfg.motors_on else "motoroff"
        self.rapid_running = bool(cfg.rapid_running)
        self.signals: dict[str, int] = {self._signal_key(rig.rws.vacuum_signal):
                                        rig.rws.vacuum_active_value if cfg.vacuum_on else
                                        1 - rig.rws.vacuum_active_value}
        self._seat = self._lip_on_pad()  # engaged at reset
        self.data.eq_active[self.ids.seal_eq] = bool(cfg.vacuum_on)
        self._robot_p = self.data.mocap_pos[self.ids.wrist_mocap].copy()
        self._robot_q = self.data.mocap_quat[self.ids.wrist_mocap].copy()
        self._target_p, self._target_q = self._robot_p.copy(), self._robot_q.copy()
        self._targets: deque[tuple[np.ndarray, np.ndarray]] = deque()
        self._raw_tool = -self.data.sensordata[self.ids.ft_sensor_adr:self.ids.ft_sensor_adr + 6].copy()
        # statistics
        self.latencies: deque[float] = deque(maxlen=200_000)
        self.egm_sent = self.egm_replies = self.egm_malformed = self.egm_late_replies = 0
        self.rdt_sent = self.rdt_malformed = 0
        self.rdt_commands: list[int] = []
        self.rws_calls: list[tuple[str, str]] = []
        self.sensor_poses: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=5000)  # EGM frame
        self.cycle_overruns = 0
        self._last_send_time = 0.0
        self.sim_time = 0.0
        # sockets
        host = cfg.host
        self._egm_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._egm_sock.bind((host, 0))
        self._egm_sock.setblocking(False)
        enable_rx_timestamps(self._egm_sock)  # latencies from the kernel's arrival times
        self.egm_client = (host, int(cfg.egm_client_port if cfg.egm_client_port is not None else rig.egm.port))
        self._rdt_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._rdt_sock.bind((host, int(cfg.rdt_port if cfg.rdt_port is not None else rig.netft.rdt_port)))
        self._rdt_sock.setblocking(False)
        self.rdt_port = self._rdt_sock.getsockname()[1]
        self._rdt_client: tuple[str, int] | None = None
        self._rdt_remaining = 0
        self._rdt_sequence = 0
        self._ft_sequence = 0
        self._bias_counts = np.zeros(6)
        self.streaming = False
        self._log_dir = Path(log_dir) if log_dir is not None else None
        self.egm_log = DatagramLog(self._log_dir / "twin_egm.bin" if self._log_dir else None)
        self.rdt_log = DatagramLog(self._log_dir / "twin_rdt.bin" if self._log_dir else None)
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        self.tls_cert: str | None = None
        self._sessions: set[str] = set()
        self._nonces: set[str] = set()
        self.rws_version = rig.rws.version
        default = RW6_DEFAULT_USER if rig.rws.version == 6 else RW7_DEFAULT_USER
        self.credentials = (rig.rws.username or default[0], rig.rws.password or default[1])
        self._http = self._make_server(host, int(cfg.http_port if cfg.http_port is not None else rig.netft.http_port),
                                       _NetFTHttpHandler, tls=False)
        self.http_port = self._http.server_address[1]
        self._rws = self._make_server(host, int(cfg.rws_port if cfg.rws_port is not None else
                                                (rig.rws.port or (80 if rig.rws.version == 6 else 443))),
                                      _RwsHandler, tls=rig.rws.version == 7)
        self.rws_port = self._rws.server_address[1]

    # ------------------------------------------------------------------ set-up
    def _make_server(self, host: str, port: int, handler: type, tls: bool) -> ThreadingHTTPServer:
        twin = self

        class Handler(handler):  # type: ignore[misc, valid-type]
            pass

        Handler.twin = twin
        server = _QuietServer((host, port), Handler)
        server.daemon_threads = True
        if tls:
            cert, key = self.config.tls_cert, self.config.tls_key
            if cert is None or key is None:
                self._tmp = tempfile.TemporaryDirectory(prefix="suction_twin_")
                cert, key = _self_signed_certificate(Path(self._tmp.name))
            context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
            context.load_cert_chain(cert, key)
            server.socket = context.wrap_socket(server.socket, server_side=True)
            self.tls_cert = cert
        return server

    def start(self) -> Twin:
        """Start the controller, RDT and HTTP threads."""
        self._stop.clear()
        for name, target in (("twin-egm", self._controller_loop), ("twin-rdt", self._rdt_loop),
                             ("twin-http", self._http.serve_forever), ("twin-rws", self._rws.serve_forever)):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        return self

    def stop(self) -> None:
        """Stop every thread and close the sockets."""
        self._stop.set()
        self._http.shutdown()
        self._rws.shutdown()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._threads.clear()
        self._http.server_close()
        self._rws.server_close()
        self._egm_sock.close()
        self._rdt_sock.close()
        self.egm_log.close()
        self.rdt_log.close()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> Twin:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ addresses
    @property
    def rws_url(self) -> str:
        scheme = "https" if self.rws_version == 7 else "http"
        return f"{scheme}://{self.config.host}:{self.rws_port}"

    def rig_overrides(self) -> dict[str, Any]:
        """Overrides that point a rig config at this twin's (possibly ephemeral) ports."""
        rws: dict[str, Any] = {"host": self.config.host, "port": self.rws_port}
        if self.rws_version == 7 and self.tls_cert:
            rws["ca_file"] = self.tls_cert
        return {"netft": {"host": self.config.host, "rdt_port": self.rdt_port, "http_port": self.http_port},
                "rws": rws,
                "episode": {"reset_url": f"{self.rws_url}/twin/reset-scene"}}

    def set_egm_client(self, address: tuple[str, int]) -> None:
        """Where the EgmRobot datagrams go (the UDPUC device's remote address)."""
        self.egm_client = (str(address[0]), int(address[1]))

    # ------------------------------------------------------------------ ground truth and control
    def object_angle(self) -> float:
        with self._lock:
            return float(self.sim.object_angle())

    @property
    def sealed(self) -> bool:
        return bool(self.data.eq_active[self.ids.seal_eq])

    @property
    def vacuum_on(self) -> bool:
        return self.signals.get(self._signal_key(self.rig.rws.vacuum_signal)) == self.rig.rws.vacuum_active_value

    def robot_pose_world(self) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            return self._robot_p.copy(), self._robot_q.copy()

    def robot_pose_task(self) -> tuple[np.ndarray, np.ndarray]:
        """The robot's wrist pose in the task frame (as the sim's observation has it)."""
        with self._lock:
            return self.sim._wrist_pose_task()

    def true_wrench(self) -> np.ndarray:
        """The sim's noise-free compensated reading (what the observation should approximate)."""
        with self._lock:
            return self.sim._sensor.true_wrench(self.data, self.ids)

    def reset_faults(self) -> None:
        """All faults off (in place: the running threads keep their reference)."""
        for f in dataclasses.fields(TwinFaults):
            setattr(self.faults, f.name, f.default)

    def set_motors(self, on: bool) -> None:
        self.ctrl_state = "motoron" if on else "motoroff"

    def reset_scene(self) -> None:
        """Put the block back flat on the table and the cup at rest, the wrist where it is."""
        with self._lock:
            sim, ids = self.sim, self.ids
            p = sim.perturbation
            qpos = sim.init_qpos.copy()
            qpos[ids.block_qpos + 2] += p.table_z_offset
            qpos[ids.cup_qpos:ids.cup_qpos + 6] = 0.0
            self.data.qpos[:] = qpos
            self.data.qvel[:] = 0.0
            self.data.eq_active[ids.seal_eq] = False
            mujoco.mj_forward(self.model, self.data)
            sim._edge_start_list = sim._edge_points_world().tolist()

    def state(self) -> dict[str, Any]:
        """Ground truth as plain values (``/twin/state``)."""
        with self._lock:
            p, q = self.sim._wrist_pose_task()
            return {"object_angle": float(self.sim.object_angle()), "sealed": self.sealed, "vacuum": self.vacuum_on,
                    "wrist_position": p.tolist(), "wrist_quat": q.tolist(), "ctrl_state": self.ctrl_state,
                    "rapid_running": self.rapid_running, "sim_time": self.sim_time,
                    "true_wrench": self.sim._sensor.true_wrench(self.data, self.ids).tolist()}

    def stats(self) -> dict[str, Any]:
        """Counters and the EGM reply latency percentiles (``/twin/stats``)."""
        lat = np.array(self.latencies) if self.latencies else np.zeros(0)
        pct = {f"latency_p{q}_ms": float(np.percentile(lat, q) * 1e3) if len(lat) else math.nan for q in (50, 99)}
        return {"egm_sent": self.egm_sent, "egm_replies": self.egm_replies, "egm_malformed": self.egm_malformed,
                "egm_late_replies": self.egm_late_replies, "rdt_sent": self.rdt_sent,
                "rdt_malformed": self.rdt_malformed, "rdt_commands": list(self.rdt_commands),
                "rws_calls": len(self.rws_calls), "cycle_overruns": self.cycle_overruns,
                "latency_max_ms": float(lat.max() * 1e3) if len(lat) else math.nan, **pct}

    # ------------------------------------------------------------------ physics and the robot
    def _robot_running(self) -> bool:
        return self.rapid_running and self.ctrl_state == "motoron"

    def _advance_robot(self) -> tuple[np.ndarray, np.ndarray]:
        """The robot's pose after this cycle: the lagged set-point within the speed limits."""
        cfg = self.config
        self._targets.append((self._target_p, self._target_q))
        while len(self._targets) > max(0, cfg.robot_lag_cycles) + 1:
            self._targets.popleft()
        goal_p, goal_q = self._targets[0]
        if not self._robot_running():
            return self._robot_p, self._robot_q
        dp = goal_p - self._robot_p
        dr = quat_to_rotvec(quat_mul(goal_q if np.dot(goal_q, self._robot_q) >= 0 else -goal_q,
                                     self._robot_q * np.array([1.0, -1.0, -1.0, -1.0])))
        max_p, max_r = cfg.robot_max_speed * EGM_CYCLE, cfg.robot_max_angular_speed * EGM_CYCLE
        scale = min(1.0, max_p / max(np.linalg.norm(dp), 1e-12), max_r / max(np.linalg.norm(dr), 1e-12))
        return self._robot_p + scale * dp, quat_normalize(quat_mul(rotvec_to_quat(scale * dr), self._robot_q))

    def _step_physics(self, new_p: np.ndarray, new_q: np.ndarray) -> None:
        """One EGM cycle of physics, the wrist moving linearly from its pose to the new one."""
        m, d, ids = self.model, self.data, self.ids
        mocap = ids.wrist_mocap
        start_p, start_q = self._robot_p, self._robot_q
        moving = not (np.array_equal(new_p, start_p) and np.array_equal(new_q, start_q))
        for k in range(1, self._substeps + 1):
            if moving:
                s = k / self._substeps
                d.mocap_pos[mocap] = start_p + s * (new_p - start_p)
                d.mocap_quat[mocap] = quat_slerp(start_q, new_q, s)
            mujoco.mj_step(m, d)
            self.sim_time += m.opt.timestep
            if int(round(self.sim_time / m.opt.timestep)) % self._check_every == 0:
                self.sim._check_seal()
        self._robot_p, self._robot_q = new_p.copy(), new_q.copy()
        if self.vacuum_on and not self.sealed:
            self._try_engage()
        self._raw_tool = -d.sensordata[ids.ft_sensor_adr:ids.ft_sensor_adr + 6].copy()

    def _lip_on_pad(self) -> Pose:
        """The lip's pose relative to the pad."""
        d, ids = self.data, self.ids
        lip = Pose(d.xpos[ids.lip_body].copy(), matrix_to_quat(d.xmat[ids.lip_body].reshape(3, 3)))
        pad = Pose(d.xpos[ids.pad_body].copy(), matrix_to_quat(d.xmat[ids.pad_body].reshape(3, 3)))
        return pad.inverse() * lip

    def _try_engage(self) -> None:
        """Seal when the lip sits on its seat on the pad (the weld's engaged relative pose)."""
        rel = self._lip_on_pad()
        seat = self._seat
        if (np.linalg.norm(rel.position - seat.position) <= self.config.seal_engage_distance
                and quat_angle(rel.quat, seat.quat) < math.radians(5.0)):
            self.data.eq_active[self.ids.seal_eq] = True

    def sensor_wrench(self) -> np.ndarray:
        """The box's reading now (sensor frame, SI): raw wrench, offset and noise, before its bias."""
        tool = self._raw_tool + np.asarray(self.faults.wrench_offset, dtype=np.float64)
        force = self._sensor_R.T @ tool[:3]
        torque = self._sensor_R.T @ (tool[3:] - np.cross(self._sensor_p, tool[:3]))
        return np.concatenate([force, torque]) + self._sensor_offset + self.rng.normal(0.0, 1.0, 6) * self._noise_std

    # ------------------------------------------------------------------ the EGM controller
    def _controller_loop(self) -> None:
        _set_realtime(self.config.realtime_priority)
        sock, faults = self._egm_sock, self.faults
        delay_line = _DelayLine()
        seqno = 0
        t0 = time.monotonic()
        next_tick = t0
        pending: dict[int, float] = {}  # tm -> send time (time.time()) of EgmRobots awaiting their answer
        while not self._stop.is_set():
            next_tick += EGM_CYCLE
            now = time.monotonic()
            if now - next_tick > 10 * EGM_CYCLE:  # far behind (a stall): skip ahead
                self.cycle_overruns += 1
                next_tick = now
            with self._lock:
                new_p, new_q = self._advance_robot()
                self._step_physics(new_p, new_q)
                robot_p, robot_q = self._robot_p.copy(), self._robot_q.copy()
                target_p, target_q = self._target_p.copy(), self._target_q.copy()
            if self.rapid_running and not faults.egm_silence:
                seqno += 1
                tm = int((time.monotonic() - t0) * 1e3) & 0xFFFFFFFF
                fb = self.egm_from_world * Pose(robot_p, robot_q)
                if any(faults.feedback_offset):
                    fb = Pose(fb.position + np.asarray(faults.feedback_offset, dtype=np.float64), fb.quat)
                planned = self.egm_from_world * Pose(target_p, target_q)
                motors = egm_pb.MOTORS_ON if self.ctrl_state == "motoron" else egm_pb.MOTORS_OFF
                mci = egm_pb.MCI_RUNNING if self._robot_running() else egm_pb.MCI_STOPPED
                data = encode_robot(seqno, tm, fb.position, fb.quat, planned.position, planned.quat, motors, mci,
                                    egm_pb.RAPID_RUNNING, convergence=bool(np.allclose(robot_p, target_p, atol=1e-4)))
                self._last_send_time = time.time()
                self._emit(sock, data, self.egm_client, delay_line, faults.egm_loss, faults.egm_reorder,
                           faults.egm_delay, faults.egm_garbage, self.egm_log, EGM)
                pending[tm] = self._last_send_time
                if len(pending) > 64:
                    pending.pop(next(iter(pending)))
                self.egm_sent += 1
            # answers until the next tick
            while True:
                now = time.monotonic()
                for data, address in delay_line.due(now):
                    self._send(sock, data, address, self.egm_log, EGM)
                wait = min(next_tick, delay_line.next_time()) - now
                if wait <= 0:
                    break
                ready, _, _ = select.select([sock], [], [], wait)
                if not ready:
                    continue
                try:
                    data, _, t_rx = recv_timestamped(sock)
                except OSError:
                    continue
                self.egm_log.write(EGM, RX, data)
                try:
                    answer = decode_sensor(data)
                except MalformedDatagram:
                    self.egm_malformed += 1
                    continue
                sent = pending.pop(answer.tm, None)
                if sent is None:
                    self.egm_late_replies += 1
                else:
                    self.latencies.append(t_rx - sent)
                self.egm_replies += 1
                world = self._world_from_egm * Pose(answer.position, answer.quat)
                with self._lock:
                    self._target_p, self._target_q = world.position, world.quat
                self.sensor_poses.append((time.monotonic(), answer.position, answer.quat))

    def _send(self, sock: socket.socket, data: bytes, address: tuple[str, int], log: DatagramLog,
              channel: int) -> None:
        with contextlib.suppress(OSError):
            sock.sendto(data, address)
        log.write(channel, TX, data)

    def _emit(self, sock: socket.socket, data: bytes, address: tuple[str, int], delay_line: _DelayLine, loss: float,
              reorder: float, delay: float, garbage: float, log: DatagramLog, channel: int) -> None:
        """Send one datagram through the fault model: loss, garbage, reordering, delay."""
        rng = self._fault_rng
        if loss and rng.random() < loss:
            return
        if garbage and rng.random() < garbage:
            size = int(rng.integers(1, 80))
            if channel == RDT and size % 36 == 0:
                size += 1  # record-sized noise is a record: RDT has no checksum, only the status word
            data = rng.bytes(size)
        if delay_line.held is not None:  # a held datagram goes after this one
            held, delay_line.held = delay_line.held, None
            self._deliver(sock, data, address, delay_line, delay, log, channel)
            self._deliver(sock, held[0], held[1], delay_line, delay, log, channel)
            return
        if reorder and rng.random() < reorder:
            delay_line.held = (data, address)
            return
        self._deliver(sock, data, address, delay_line, delay, log, channel)

    def _deliver(self, sock: socket.socket, data: bytes, address: tuple[str, int], delay_line: _DelayLine,
                 delay: float, log: DatagramLog, channel: int) -> None:
        if delay > 0:
            delay_line.push(time.monotonic() + delay, data, address)
        else:
            self._send(sock, data, address, log, channel)

    def inject_egm(self, data: bytes) -> None:
        """Send raw bytes to the EGM client (malformed-datagram tests)."""
        self._send(self._egm_sock, data, self.egm_client, self.egm_log, EGM)

    def inject_rdt(self, data: bytes) -> None:
        """Send raw bytes to the RDT client, if one is streaming."""
        if self._rdt_client is not None:
            self._send(self._rdt_sock, data, self._rdt_client, self.rdt_log, RDT)

    # ------------------------------------------------------------------ the Net F/T box
    def _rdt_loop(self) -> None:
        sock, faults = self._rdt_sock, self.faults
        delay_line = _DelayLine()
        period = 1.0 / max(1.0, self.config.rdt_rate)
        next_send = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            for data, address in delay_line.due(now):
                self._send(sock, data, address, self.rdt_log, RDT)
            if self.streaming and now >= next_send:
                next_send = max(next_send + period, now - 5 * period)
                self._ft_sequence += 1
                if not faults.rdt_silence and self._rdt_client is not None:
                    with self._lock:
                        wrench = self.sensor_wrench()
                    counts = np.asarray(self.calibration.to_counts(wrench), dtype=np.int64) - self._bias_counts
                    counts = np.clip(counts, -2**31, 2**31 - 1).astype(np.int64)
                    self._rdt_sequence = (self._rdt_sequence + 1) & 0xFFFFFFFF
                    record = RdtRecord(self._rdt_sequence, self._ft_sequence & 0xFFFFFFFF, int(faults.rdt_status),
                                       tuple(int(c) for c in counts))  # type: ignore[arg-type]
                    self._emit(sock, record.pack(), self._rdt_client, delay_line, faults.rdt_loss, faults.rdt_reorder,
                               faults.rdt_delay, faults.rdt_garbage, self.rdt_log, RDT)
                    self.rdt_sent += 1
                    if self._rdt_remaining > 0:
                        self._rdt_remaining -= 1
                        if self._rdt_remaining == 0:
                            self.streaming = False
            wait = min(next_send if self.streaming else now + 0.02, delay_line.next_time()) - time.monotonic()
            ready, _, _ = select.select([sock], [], [], max(0.0, wait))
            if ready:
                try:
                    data, address = sock.recvfrom(2048)
                except OSError:
                    continue
                self.rdt_log.write(RDT, RX, data)
                try:
                    command, count = parse_request(data)
                except MalformedDatagram:
                    self.rdt_malformed += 1
                    continue
                self.rdt_commands.append(command)
                if command in (CMD_START_REALTIME, CMD_START_BUFFERED):
                    self._rdt_client = address
                    self._rdt_remaining = count
                    self.streaming = True
                    next_send = time.monotonic()
                elif command == CMD_STOP:
                    self.streaming = False
                elif command == CMD_SET_SOFTWARE_BIAS:
                    with self._lock:
                        wrench = self.sensor_wrench()
                    self._bias_counts = np.asarray(self.calibration.to_counts(wrench), dtype=np.int64)

    def netft_xml(self) -> str:
        cfg = self.config
        return ("<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<netft>\n"
                "<setserial>FT-TWIN</setserial>\n<prodname>suction_gym digital twin Net F/T</prodname>\n"
                f"<cfgcpf>{int(cfg.counts_per_force)}</cfgcpf>\n<cfgcpt>{int(cfg.counts_per_torque)}</cfgcpt>\n"
                f"<scfgfu>{cfg.force_unit}</scfgfu>\n<scfgtu>{cfg.torque_unit}</scfgtu>\n"
                f"<comrdtrate>{int(cfg.rdt_rate)}</comrdtrate>\n<runstat>0</runstat>\n</netft>\n")

    # ------------------------------------------------------------------ RWS
    @staticmethod
    def _signal_key(path: str) -> str:
        return urllib.parse.unquote(path.strip("/"))

    def check_auth(self, handler: BaseHTTPRequestHandler) -> tuple[bool, dict[str, str]]:
        """Whether the request is authenticated; headers to add (cookies or a challenge)."""
        if self.faults.rws_auth_failure:
            return False, self._challenge()
        cookies = handler.headers.get("Cookie", "")
        for part in cookies.split(";"):
            name, _, value = part.strip().partition("=")
            if name == "-http-session-" and value in self._sessions:
                return True, {}
        auth = handler.headers.get("Authorization", "")
        user, password = self.credentials
        ok = False
        if self.rws_version == 7 and auth.startswith("Basic "):
            with contextlib.suppress(ValueError):
                ok = base64.b64decode(auth[6:]).decode() == f"{user}:{password}"
        elif self.rws_version == 6 and auth.startswith("Digest "):
            from suction_gym.hardware.rws import _parse_challenge

            params = _parse_challenge(auth)
            if params.get("nonce") in self._nonces and params.get("username") == user:
                expected = digest_response(user, password, handler.command, params.get("uri", ""),
                                           {"realm": DIGEST_REALM, "nonce": params["nonce"], "qop": "auth"},
                                           int(params.get("nc", "1"), 16), params.get("cnonce", ""))
                ok = _parse_challenge(expected).get("response") == params.get("response")
        if not ok:
            return False, self._challenge()
        token = secrets.token_hex(12)
        self._sessions.add(token)
        return True, {"Set-Cookie": f"-http-session-={token}; Path=/; HttpOnly"}

    def _challenge(self) -> dict[str, str]:
        if self.rws_version == 7:
            return {"WWW-Authenticate": 'Basic realm="RWS"'}
        nonce = secrets.token_hex(16)
        self._nonces.add(nonce)
        return {"WWW-Authenticate": f'Digest realm="{DIGEST_REALM}", domain="", qop="auth", nonce="{nonce}", '
                                    'algorithm=MD5, stale=FALSE'}

    def handle_rws(self, method: str, path: str, query: dict[str, str], form: dict[str, str]) -> tuple[int, Any]:
        """One RWS call on the twin's controller; (status, JSON body or None)."""
        v6 = self.rws_version == 6
        action = query.get("action")

        def state(kind: str, **values: Any) -> dict[str, Any]:
            item = {"_type": kind, "_title": kind.split("-")[-1], **values}
            return {"_embedded": {"_state": [item]}} if v6 else {"state": [item]}

        def error(status: int, message: str) -> tuple[int, Any]:
            return status, {"status": {"code": -1, "msg": message}}

        if path in ("/rw/panel/ctrlstate", "/rw/panel/ctrl-state"):
            if (path == "/rw/panel/ctrlstate") != v6:
                return error(404, "no such resource in this RobotWare")
            if method == "GET":
                return 200, state("pnl-ctrlstate", ctrlstate=self.ctrl_state)
            if v6 and action != "setctrlstate":
                return error(400, "unknown action")
            wanted = form.get("ctrl-state")
            if wanted not in ("motoron", "motoroff"):
                return error(400, f"bad ctrl-state {wanted!r}")
            self.ctrl_state = wanted
            return 204, None
        if path == "/rw/panel/opmode" and method == "GET":
            return 200, state("pnl-opmode", opmode="AUTO")
        if path == "/rw/rapid/execution" and method == "GET":
            return 200, state("rap-execution", ctrlexecstate="running" if self.rapid_running else "stopped",
                              cycle="once")
        if path.startswith("/rw/rapid/execution") and method == "POST":
            op = action if v6 else path.rsplit("/", 1)[-1]
            if v6 and path != "/rw/rapid/execution" or not v6 and path not in (
                    "/rw/rapid/execution/start", "/rw/rapid/execution/stop"):
                return error(404, "no such resource in this RobotWare")
            if op == "start":
                if self.ctrl_state != "motoron":
                    return error(400, "Operation not allowed: motors are off")
                self.rapid_running = True
                return 204, None
            if op == "stop":
                self.rapid_running = False
                return 204, None
            return error(400, f"unknown action {op!r}")
        if path.startswith("/rw/iosystem/signals/"):
            rest = path[len("/rw/iosystem/signals/"):]
            write = (method == "POST" and (action == "set" if v6 else rest.endswith("/set-value")))
            if write and not v6:
                rest = rest[: -len("/set-value")]
            key = self._signal_key(rest)
            if key not in self.signals:
                return error(404, f"no signal {key!r}")
            if method == "GET":
                return 200, state("ios-signal", name=key.rsplit("/", 1)[-1], lvalue=str(self.signals[key]), type="DO")
            if not write:
                return error(400, "unknown action")
            try:
                value = int(form.get("lvalue", ""))
            except ValueError:
                return error(400, "lvalue must be 0 or 1")
            if value not in (0, 1):
                return error(400, "lvalue must be 0 or 1")
            self.signals[key] = value
            if key == self._signal_key(self.rig.rws.vacuum_signal) and not self.vacuum_on:
                with self._lock:
                    self.data.eq_active[self.ids.seal_eq] = False
            return 204, None
        return error(404, f"no resource {path}")

    def handle_twin(self, method: str, path: str, form: dict[str, str]) -> tuple[int, Any]:
        """The twin-only control endpoints."""
        if path == "/twin/state" and method == "GET":
            return 200, self.state()
        if path == "/twin/stats" and method == "GET":
            return 200, self.stats()
        if path == "/twin/reset-scene" and method == "POST":
            self.reset_scene()
            return 204, None
        if path == "/twin/faults" and method == "POST":
            try:
                self.faults.update(**form)
            except (KeyError, ValueError) as error:
                return 400, {"error": str(error)}
            return 200, dataclasses.asdict(self.faults)
        if path == "/twin/motors" and method == "POST":
            self.set_motors(form.get("on", "1") in ("1", "true"))
            return 204, None
        if path == "/twin/egm-client" and method == "POST":
            self.set_egm_client((form.get("host", self.config.host), int(form["port"])))
            return 204, None
        return 404, {"error": f"no twin endpoint {method} {path}"}


class _QuietServer(ThreadingHTTPServer):
    """A threading HTTP server that does not print clients going away (timeouts, closed TLS)."""

    daemon_threads = True

    def handle_error(self, request: Any, client_address: Any) -> None:
        import sys

        if not isinstance(sys.exc_info()[1], (OSError, ssl.SSLError)):
            super().handle_error(request, client_address)


class _TwinHandler(BaseHTTPRequestHandler):
    """HTTP/1.1 keep-alive handler base: JSON answers, quiet logs."""

    protocol_version = "HTTP/1.1"
    twin: Twin

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002  (the base class's name)
        pass

    def _answer(self, status: int, body: bytes, content_type: str, headers: dict[str, str] | None = None) -> None:
        self.send_response(status)
        for name, value in (headers or {}).items():
            self.send_header(name, value)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _form(self) -> dict[str, str]:
        length = int(self.headers.get("Content-Length", "0") or 0)
        raw = self.rfile.read(length).decode("utf-8", "replace") if length else ""
        if raw.startswith("{"):
            with contextlib.suppress(ValueError):
                return {k: v if isinstance(v, str) else json.dumps(v) for k, v in json.loads(raw).items()}
        return dict(urllib.parse.parse_qsl(raw))


class _NetFTHttpHandler(_TwinHandler):
    def do_GET(self) -> None:  # noqa: N802  (http.server's name)
        if urllib.parse.urlsplit(self.path).path == "/netftapi2.xml":
            self._answer(200, self.twin.netft_xml().encode(), "text/xml")
        else:
            self._answer(404, b"not found", "text/plain")


class _RwsHandler(_TwinHandler):
    def _handle(self) -> None:
        twin = self.twin
        split = urllib.parse.urlsplit(self.path)
        query = dict(urllib.parse.parse_qsl(split.query))
        form = self._form() if self.command == "POST" else {}
        if split.path.startswith("/twin/"):
            status, body = twin.handle_twin(self.command, split.path, form)
            self._answer(status, json.dumps(body).encode() if body is not None else b"", "application/json")
            return
        if twin.faults.rws_delay > 0:
            time.sleep(twin.faults.rws_delay)
        ok, headers = twin.check_auth(self)
        twin.rws_calls.append((self.command, self.path))
        if not ok:
            self._answer(401, b"<html><body>401 Unauthorized</body></html>", "text/html", headers)
            return
        status, body = twin.handle_rws(self.command, split.path, query, form)
        content_type = "application/json" if twin.rws_version == 6 else "application/hal+json;v=2.0"
        self._answer(status, json.dumps(body).encode() if body is not None else b"", content_type, headers)

    do_GET = _handle  # noqa: N815
    do_POST = _handle  # noqa: N815


def loopback_rig_config(config: str | Path | RigConfig = "twin", overrides: dict[str, Any] | None = None,
                        ) -> RigConfig:
    """A rig config for a twin on loopback with free ports: tests and benchmarks run side by side.

    The EGM port is picked free now (the controller must know it before the client
    starts); the twin's RDT, HTTP and RWS ports are 0 (the twin's :meth:`Twin.rig_overrides`
    then tells the env where they are).
    """
    from suction_gym.config import merge
    from suction_gym.hardware.config import load_rig_config

    base = {"egm": {"host": "127.0.0.1", "port": free_udp_port()}, "netft": {"rdt_port": 0, "http_port": 0},
            "rws": {"port": 0}, "twin": {"rdt_port": 0, "http_port": 0, "rws_port": 0}}
    return load_rig_config(config, merge(base, overrides or {}))


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port free right now (bind to 0, read it, close)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def run_twin_process(rig: RigConfig, log_dir: str | None, ready: Any, stop: Any) -> None:
    """Target of a twin in its own process: start, report the ports, run until ``stop``."""
    twin = Twin(rig, log_dir).start()
    try:
        ready.send({"rdt_port": twin.rdt_port, "http_port": twin.http_port, "rws_port": twin.rws_port,
                    "rws_url": twin.rws_url, "tls_cert": twin.tls_cert, "overrides": twin.rig_overrides(),
                    "pid": os.getpid()})
        while not stop.wait(0.1):
            pass
    finally:
        twin.stop()


def start_twin_process(rig: RigConfig, log_dir: str | None = None,
                       timeout: float = 60.0) -> tuple[Any, Callable[[], None], dict[str, Any]]:
    """A twin in a spawned process (for benchmarks): (process, stop function, its ports)."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    parent, child = ctx.Pipe(duplex=False)
    stop = ctx.Event()
    process = ctx.Process(target=run_twin_process, args=(rig, log_dir, child, stop), daemon=True)
    with without_main_module():
        process.start()
    if not parent.poll(timeout):
        process.kill()
        raise RuntimeError("the twin process did not start")
    info = parent.recv()

    def shutdown() -> None:
        stop.set()
        process.join(5.0)
        if process.is_alive():
            process.kill()

    return process, shutdown, info
