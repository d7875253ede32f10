"""The twin's EGM controller: an ``EgmRobot`` every 4 ms, the robot moved to each ``EgmSensor`` answer.

Like RobotWare's EGM with a UDPUC device: while RAPID runs, every cycle the controller
steps the robot (:meth:`TwinRobot.cycle`), sends the feedback and planned poses (EGM
frame, mm) to the client's address through the fault model, and takes the newest
``EgmSensor`` answer as the set-point. It measures each answer's latency from the
kernel's receive time stamp to the send time of the ``EgmRobot`` it answers (matched
by ``tm``).
"""

from __future__ import annotations

import contextlib
import select
import socket
import threading
import time
from collections import deque

import numpy as np

from suction_gym.hardware.drivers import egm_pb
from suction_gym.hardware.drivers.egm import EGM_CYCLE, decode_sensor, encode_robot
from suction_gym.hardware.drivers.netutil import (
    MalformedDatagram,
    enable_rx_timestamps,
    recv_timestamped,
    set_realtime,
)
from suction_gym.hardware.geometry import Pose
from suction_gym.hardware.log import EGM, RX, DatagramLog
from suction_gym.hardware.twin.faults import FaultyLink, TwinFaults, without_fields
from suction_gym.hardware.twin.robot import TwinRobot


class EgmController:
    """The controller's EGM side (see the module docstring).

    Args:
        robot: the robot it moves.
        faults: the twin's live faults (``egm_*``, ``feedback_offset``).
        egm_from_world: the simulation's world frame in the EGM frame.
        host: the address it sends from.
        client: where ``EgmRobot`` goes (the UDPUC device's remote address).
        realtime_priority: SCHED_FIFO priority of its thread's process, or None.
        log: the controller's datagram log.
        rng: the fault draws.
    """

    def __init__(self, robot: TwinRobot, faults: TwinFaults, egm_from_world: Pose, host: str,
                 client: tuple[str, int], realtime_priority: int | None, log: DatagramLog,
                 rng: np.random.Generator) -> None:
        self.robot, self.faults = robot, faults
        self.egm_from_world = egm_from_world
        self._world_from_egm = egm_from_world.inverse()
        self.client = (str(client[0]), int(client[1]))
        self.realtime_priority = realtime_priority
        self.log = log
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, 0))
        self.sock.setblocking(False)
        enable_rx_timestamps(self.sock)  # latencies from the kernel's arrival times
        self.link = FaultyLink(self.sock, log, EGM, rng)
        self.stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the egm_foreign fault's sender
        self.stranger.bind((host, 0))
        self.latencies: deque[float] = deque(maxlen=200_000)
        self.sent = self.replies = self.malformed = self.late_replies = 0
        self.sensor_poses: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=5000)  # EGM frame
        self.cycle_overruns = 0

    def set_client(self, address: tuple[str, int]) -> None:
        """Where the EgmRobot datagrams go (the UDPUC device's remote address)."""
        self.client = (str(address[0]), int(address[1]))

    def close(self) -> None:
        self.sock.close()
        self.stranger.close()

    def run(self, stop: threading.Event) -> None:
        """The 4 ms loop, until ``stop``."""
        set_realtime(self.realtime_priority)
        robot, sock, link = self.robot, self.sock, self.link
        seqno = 0
        t0 = time.monotonic()
        next_tick = t0
        pending: dict[int, float] = {}  # tm -> send time (time.time()) of EgmRobots awaiting their answer
        while not stop.is_set():
            next_tick += EGM_CYCLE
            now = time.monotonic()
            if now - next_tick > 10 * EGM_CYCLE:  # far behind (a stall): skip ahead
                self.cycle_overruns += 1
                next_tick = now
            robot_p, robot_q, target_p, target_q = robot.cycle()
            faults = self.faults.current
            if robot.rapid_running and not faults.egm_silence:
                seqno += 1
                tm = int((time.monotonic() - t0) * 1e3) & 0xFFFFFFFF
                fb = self.egm_from_world * Pose(robot_p, robot_q)
                if any(faults.feedback_offset):
                    fb = Pose(fb.position + np.asarray(faults.feedback_offset, dtype=np.float64), fb.quat)
                planned = self.egm_from_world * Pose(target_p, target_q)
                motors = egm_pb.MOTORS_ON if robot.motors_on else egm_pb.MOTORS_OFF
                mci = egm_pb.MCI_RUNNING if robot.running else egm_pb.MCI_STOPPED
                data = encode_robot(seqno, tm, fb.position, fb.quat, planned.position, planned.quat, motors, mci,
                                    egm_pb.RAPID_RUNNING, convergence=bool(np.abs(robot_p - target_p).max() <= 1e-4))
                sent = time.time()
                if faults.egm_foreign:
                    higher = fb.position + np.array([0.0, 0.0, 0.03])
                    with contextlib.suppress(OSError):
                        self.stranger.sendto(encode_robot(seqno, tm, higher, fb.quat, planned.position, planned.quat,
                                                          motors, mci, egm_pb.RAPID_RUNNING), self.client)
                if faults.egm_missing or any(faults.egm_jump):
                    bad = data
                    if any(faults.egm_jump):
                        jumped = fb.position + np.asarray(faults.egm_jump, dtype=np.float64)
                        bad = encode_robot(seqno, tm, jumped, fb.quat, planned.position, planned.quat, motors, mci,
                                           egm_pb.RAPID_RUNNING)
                    if faults.egm_missing:
                        bad = without_fields(bad, faults.egm_missing)
                    link.emit(bad, self.client)
                    if not faults.egm_bad_then_genuine:
                        data = b""
                if data:
                    link.emit(data, self.client, faults.egm_loss, faults.egm_reorder, faults.egm_delay,
                              faults.egm_garbage)
                pending[tm] = sent
                if len(pending) > 64:
                    pending.pop(next(iter(pending)))
                self.sent += 1
            # answers until the next tick
            while True:
                now = time.monotonic()
                link.send_due(now)
                wait = min(next_tick, link.next_time()) - now
                if wait <= 0:
                    break
                ready, _, _ = select.select([sock], [], [], wait)
                if not ready:
                    continue
                try:
                    data, _, t_rx = recv_timestamped(sock)
                except OSError:
                    continue
                self.log.write(EGM, RX, data)
                try:
                    answer = decode_sensor(data)
                except MalformedDatagram:
                    self.malformed += 1
                    continue
                sent_at = pending.pop(answer.tm, None)
                if sent_at is None:
                    self.late_replies += 1
                else:
                    self.latencies.append(t_rx - sent_at)
                self.replies += 1
                world = self._world_from_egm * Pose(answer.position, answer.quat)
                robot.set_target(world.position, world.quat)
                self.sensor_poses.append((time.monotonic(), answer.position, answer.quat))
