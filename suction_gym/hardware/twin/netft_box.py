"""The twin's Net F/T box: the sensor on the robot's wrist, the RDT stream, ``/netftapi2.xml``.

It answers RDT requests on UDP (start real-time or buffered, stop, software bias) and
streams 36-byte records at ``rdt_rate`` to whoever asked, through the fault model.
The wrench is the simulation's raw reading on the tool (the cup's weight included),
moved into the sensor frame of ``sensor_in_tool``, plus the box's zero offset and the
preset's noise, minus the box's software bias, in counts.
"""

from __future__ import annotations

import contextlib
import select
import socket
import threading
import time

import numpy as np

from suction_gym.hardware.config import TwinConfig
from suction_gym.hardware.drivers.netft import (
    CMD_SET_SOFTWARE_BIAS,
    CMD_START_BUFFERED,
    CMD_START_REALTIME,
    CMD_STOP,
    NetFTCalibration,
    RdtRecord,
    parse_request,
)
from suction_gym.hardware.drivers.netutil import MalformedDatagram
from suction_gym.hardware.geometry import Pose
from suction_gym.hardware.log import RDT, RX, DatagramLog
from suction_gym.hardware.twin.faults import FaultyLink, TwinFaults
from suction_gym.hardware.twin.http import HttpRequest, HttpResponse
from suction_gym.hardware.twin.robot import TwinRobot

_INT32_MIN, _INT32_MAX = -2**31, 2**31 - 1


class NetFTBox:
    """The box (see the module docstring).

    Args:
        robot: where the wrench comes from.
        faults: the twin's live faults (``rdt_*``, ``wrench_offset``).
        config: the twin's settings (rate, offset, calibration and units).
        sensor_in_tool: the sensor frame's pose in the tool frame.
        host, port: the RDT address it serves (port 0: a free one).
        log: the box's datagram log.
        rng: noise and fault draws.
    """

    def __init__(self, robot: TwinRobot, faults: TwinFaults, config: TwinConfig, sensor_in_tool: Pose, host: str,
                 port: int, log: DatagramLog, rng: np.random.Generator) -> None:
        self.robot, self.faults, self.config = robot, faults, config
        self._sensor_R, self._sensor_p = sensor_in_tool.rotation, sensor_in_tool.position
        # the tool-frame wrench to the sensor frame in one product: f_s = R^T f, t_s = R^T (t - p x f)
        rt = self._sensor_R.T
        px = np.array([[0.0, -self._sensor_p[2], self._sensor_p[1]], [self._sensor_p[2], 0.0, -self._sensor_p[0]],
                       [-self._sensor_p[1], self._sensor_p[0], 0.0]])
        self._sensor_from_tool = np.block([[rt, np.zeros((3, 3))], [-rt @ px, rt]])
        self._offset = np.asarray(config.sensor_offset, dtype=np.float64)
        self._noise_std = robot.noise_std()
        self.rng = rng
        self.calibration = NetFTCalibration(config.counts_per_force, config.counts_per_torque, config.force_unit,
                                            config.torque_unit)
        self.log = log
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, int(port)))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.link = FaultyLink(self.sock, log, RDT, rng)
        self.stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the rdt_foreign fault's sender
        self.stranger.bind((host, 0))
        self.client: tuple[str, int] | None = None
        self._remaining = 0
        self._rdt_sequence = 0
        self._ft_sequence = 0
        self._bias_counts = np.zeros(6, dtype=np.int64)
        self.streaming = False
        self._once_done: object | None = None  # the faults whose rdt_status_once was sent
        self.sent = self.malformed = 0
        self._drift: tuple[tuple[float, ...], float] = ((0.0,) * 6, 0.0)  # the sensor drift's rate, since when
        self.commands: list[int] = []

    def close(self) -> None:
        self.sock.close()
        self.stranger.close()

    def sensor_wrench(self) -> np.ndarray:
        """The box's reading now (sensor frame, SI): raw wrench, offset and noise, before its bias."""
        tool = self.robot.tool_wrench()
        faults = self.faults.current
        if any(faults.wrench_offset):
            tool = tool + np.asarray(faults.wrench_offset, dtype=np.float64)
        drift = faults.ft_drift
        if drift != self._drift[0]:  # a new drift rate: it grows from now
            self._drift = (drift, time.monotonic())
        if any(drift):
            tool = tool + np.asarray(drift, dtype=np.float64) * (time.monotonic() - self._drift[1])
        return self._sensor_from_tool @ tool + self._offset + self.rng.normal(0.0, 1.0, 6) * self._noise_std

    def xml(self) -> str:
        """The box's ``netftapi2.xml``: serial, calibration, units, rate."""
        cfg = self.config
        return ("<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<netft>\n"
                "<setserial>FT-TWIN</setserial>\n<prodname>suction_gym digital twin Net F/T</prodname>\n"
                f"<cfgcpf>{int(cfg.counts_per_force)}</cfgcpf>\n<cfgcpt>{int(cfg.counts_per_torque)}</cfgcpt>\n"
                f"<scfgfu>{cfg.force_unit}</scfgfu>\n<scfgtu>{cfg.torque_unit}</scfgtu>\n"
                f"<comrdtrate>{int(cfg.rdt_rate)}</comrdtrate>\n<runstat>0</runstat>\n</netft>\n")

    def answer(self, request: HttpRequest) -> HttpResponse:
        """The box's web server (an :class:`~.http.HttpResource`): ``GET /netftapi2.xml``."""
        if request.method == "GET" and request.path == "/netftapi2.xml":
            return HttpResponse(200, self.xml().encode(), "text/xml")
        return HttpResponse(404, b"not found", "text/plain")

    def _record(self, status: int) -> bytes:
        # np.clip's Python-level checks cost more than the rest of a record: the ufuncs instead (1 kHz)
        raw = np.minimum(np.maximum(np.rint(self.sensor_wrench() / self.calibration.scale), _INT32_MIN), _INT32_MAX)
        counts = np.minimum(np.maximum(raw.astype(np.int64) - self._bias_counts, _INT32_MIN), _INT32_MAX)
        self._rdt_sequence = (self._rdt_sequence + 1) & 0xFFFFFFFF
        return RdtRecord(self._rdt_sequence, self._ft_sequence & 0xFFFFFFFF, int(status),
                         tuple(counts.tolist())).pack()  # type: ignore[arg-type]

    def run(self, stop: threading.Event) -> None:
        """Stream and answer requests until ``stop``."""
        sock, link = self.sock, self.link
        period = 1.0 / max(1.0, self.config.rdt_rate)
        next_send = time.monotonic()
        while not stop.is_set():
            now = time.monotonic()
            link.send_due(now)
            if self.streaming and now >= next_send:
                next_send = max(next_send + period, now - 5 * period)
                self._ft_sequence += 1
                faults = self.faults.current
                if not faults.rdt_silence and self.client is not None:
                    if faults.rdt_foreign:
                        heavier = RdtRecord(self._rdt_sequence + 1 & 0xFFFFFFFF, self._ft_sequence & 0xFFFFFFFF, 0,
                                            (0, 0, int(50.0 / self.calibration.scale[2]), 0, 0, 0))
                        with contextlib.suppress(OSError):
                            self.stranger.sendto(heavier.pack(), self.client)
                    status = faults.rdt_status
                    if faults.rdt_status_once and self._once_done is not faults:
                        status, self._once_done = status | faults.rdt_status_once, faults
                    link.emit(self._record(status), self.client, faults.rdt_loss, faults.rdt_reorder,
                              faults.rdt_delay, faults.rdt_garbage)
                    self.sent += 1
                    if self._remaining > 0:
                        self._remaining -= 1
                        if self._remaining == 0:
                            self.streaming = False
            wait = min(next_send if self.streaming else now + 0.02, link.next_time()) - time.monotonic()
            ready, _, _ = select.select([sock], [], [], max(0.0, wait))
            if ready:
                try:
                    data, address = sock.recvfrom(2048)
                except OSError:
                    continue
                self.log.write(RDT, RX, data)
                try:
                    command, count = parse_request(data)
                except MalformedDatagram:
                    self.malformed += 1
                    continue
                self.commands.append(command)
                if command in (CMD_START_REALTIME, CMD_START_BUFFERED):
                    self.client = address
                    self._remaining = count
                    self.streaming = True
                    next_send = time.monotonic()
                elif command == CMD_STOP:
                    self.streaming = False
                elif command == CMD_SET_SOFTWARE_BIAS:
                    self._bias_counts = np.asarray(self.calibration.to_counts(self.sensor_wrench()), dtype=np.int64)
