"""ABB EGM (Externally Guided Motion) client: answers every ``EgmRobot`` with an ``EgmSensor``.

The controller sends an ``EgmRobot`` (feedback pose, planned pose, motor, EGM and RAPID
states) every 4 ms to the configured address; the client answers each with an
``EgmSensor`` carrying the Cartesian set-point (mm, quaternion scalar first) to the
sender's address. The answer must leave within the cycle whatever the env and its
agent are doing, so the loop runs in its own process (:func:`_worker_main`), with a
real-time scheduling priority where the OS grants it, and exchanges state with the
env through two seqlocked shared-memory blocks (no lock a slow reader could hold).

Per cycle the worker: parses and checks the datagram (malformed ones are counted and
dropped, late and duplicate ones by header seqno too), interpolates the env's current
motion (start -> goal over a duration, linear and slerp, like the simulated wrist),
limits the set-point's change per cycle, checks it against the workspace box and
tilt cone, answers, and checks the measured pose. It holds the last set-point (the
robot stops) when: the env asks it to, the env's heartbeat stops, a safety check
fails (the fault latches until cleared), motors are off or EGM is not running (then
it follows the measured pose so that a restart does not jump), or in dry-run mode. After
a silence longer than ``resync_after`` the set-point restarts from the measured pose and
the motion under way is cancelled; its id is reported (``lost_motion``) so that the env
knows the robot is not where it commanded.
Every datagram in and out goes to the worker's replay log.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import socket
import threading
import time
from dataclasses import dataclass
from multiprocessing.sharedctypes import RawArray
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from suction_gym.hardware.drivers import egm_pb
from suction_gym.hardware.drivers.egm_cycle import (
    EGM_CYCLE,
    CycleLimits,
    PoseLimits,
    Quat,
    Vec,
    qangle,
    qmul,
    qrot,
    rate_limit,
    slerp,
)
from suction_gym.hardware.drivers.netutil import (
    MAX_GAP,
    REORDER_WINDOW,
    MalformedDatagram,
    sequence_delta,
    set_realtime,
    starting_child,
)
from suction_gym.hardware.geometry import Pose, quat_normalize
from suction_gym.hardware.log import EGM, RX, TX, DatagramLog

Array = NDArray[np.float64]



@dataclass(frozen=True)
class EgmConfig:
    """The EGM client's socket and worker.

    Attributes:
        host, port: local address the controller sends to (its UDPUC device's remote
            address); port 0 picks a free one (tests). Bind to the interface on the
            robot's network, not 0.0.0.0.
        controller_host: the only address EgmRobot is accepted from; its port is pinned by
            the first datagram of a session (after a silence of ``resync_after`` a new
            session may pin a new one). Datagrams from anyone else are counted and dropped.
        realtime_priority: SCHED_FIFO priority of the worker (1-99); None: normal.
        resync_after: s of silence after which the set-point restarts from the measured pose.
        max_feedback_speed, max_feedback_angular_speed: how fast (m/s, rad/s) the measured
            pose can move; an EgmRobot further from the last accepted one than that allows
            in the elapsed time (at least one cycle) is malformed.
        orphan_timeout: s without the env's heartbeat after which the worker exits.
        start_timeout: s to wait for the worker to come up.
    """

    host: str = "0.0.0.0"
    port: int = 6510
    controller_host: str = "127.0.0.1"
    realtime_priority: int | None = 10
    resync_after: float = 0.1
    max_feedback_speed: float = 0.5
    max_feedback_angular_speed: float = 8.0
    orphan_timeout: float = 5.0
    start_timeout: float = 20.0


# ---------------------------------------------------------------------- messages
@dataclass(frozen=True)
class RobotMessage:
    """The parts of an ``EgmRobot`` the client uses (SI units, EGM frame)."""

    seqno: int
    tm: int
    position: Array
    quat: Array
    planned_position: Array | None
    planned_quat: Array | None
    motor_state: int
    mci_state: int
    rapid_state: int
    convergence: bool


@dataclass(frozen=True)
class SensorMessage:
    """The parts of an ``EgmSensor``: header and the planned Cartesian set-point (SI)."""

    seqno: int
    tm: int
    position: Array
    quat: Array


def _pose_tuple(cartesian: Any) -> tuple[tuple[float, float, float], tuple[float, float, float, float]] | None:
    """(position m, unit quaternion) of an EgmPose, None if absent, incomplete or not a valid pose.

    Presence, not value: protobuf's Python runtime does not enforce proto2 ``required``, so
    an absent coordinate would read as 0.
    """
    if not (cartesian.HasField("pos") and cartesian.HasField("orient")):
        return None
    p, o = cartesian.pos, cartesian.orient
    if not (p.HasField("x") and p.HasField("y") and p.HasField("z") and o.HasField("u0") and o.HasField("u1")
            and o.HasField("u2") and o.HasField("u3")):
        return None
    x, y, z = p.x * 1e-3, p.y * 1e-3, p.z * 1e-3
    w, qx, qy, qz = o.u0, o.u1, o.u2, o.u3
    norm = math.sqrt(w * w + qx * qx + qy * qy + qz * qz)
    if not (math.isfinite(x + y + z) and math.isfinite(norm) and 0.9 < norm < 1.1):
        return None
    return (x, y, z), (w / norm, qx / norm, qy / norm, qz / norm)


def _decode_robot_fast(data: bytes) -> tuple[Any, ...]:
    """The worker's parse of an EgmRobot into plain floats; raises :class:`MalformedDatagram`."""
    try:
        msg = egm_pb.EgmRobot.FromString(data)
    except Exception as error:  # noqa: BLE001  (DecodeError and whatever a broken buffer raises)
        raise MalformedDatagram(f"EgmRobot does not parse: {error}") from error
    if not msg.HasField("header") or not msg.header.HasField("seqno"):
        raise MalformedDatagram("EgmRobot without a header seqno")
    if msg.header.mtype not in (egm_pb.MSGTYPE_DATA, 0):
        raise MalformedDatagram(f"EgmRobot of message type {msg.header.mtype}")
    feedback = _pose_tuple(msg.feedBack.cartesian) if msg.HasField("feedBack") else None
    if feedback is None:
        raise MalformedDatagram("EgmRobot without a valid feedback pose")
    planned = _pose_tuple(msg.planned.cartesian) if msg.HasField("planned") else None
    return (msg.header.seqno, msg.header.tm, feedback[0], feedback[1], planned,
            msg.motorState.state if msg.HasField("motorState") else egm_pb.MOTORS_UNDEFINED,
            msg.mciState.state if msg.HasField("mciState") else egm_pb.MCI_UNDEFINED,
            msg.rapidExecState.state if msg.HasField("rapidExecState") else egm_pb.RAPID_UNDEFINED,
            bool(msg.mciConvergenceMet))


def decode_robot(data: bytes) -> RobotMessage:
    """Parse and check an ``EgmRobot``; raises :class:`MalformedDatagram`."""
    seqno, tm, p, q, planned, motor, mci, rapid, convergence = _decode_robot_fast(data)
    return RobotMessage(
        seqno=seqno, tm=tm, position=np.array(p), quat=np.array(q),
        planned_position=np.array(planned[0]) if planned else None,
        planned_quat=np.array(planned[1]) if planned else None,
        motor_state=motor, mci_state=mci, rapid_state=rapid, convergence=convergence,
    )


def _set_pose(cartesian: Any, position: Any, quat: Any) -> None:
    x, y, z = (float(v) * 1e3 for v in position)
    cartesian.pos.x, cartesian.pos.y, cartesian.pos.z = x, y, z
    w, qx, qy, qz = (float(v) for v in quat)
    cartesian.orient.u0, cartesian.orient.u1, cartesian.orient.u2, cartesian.orient.u3 = w, qx, qy, qz


def encode_robot(seqno: int, tm: int, position: ArrayLike, quat: ArrayLike, planned_position: ArrayLike,
                 planned_quat: ArrayLike, motor_state: int, mci_state: int, rapid_state: int,
                 convergence: bool = False, utilization: float = 0.0) -> bytes:
    """An ``EgmRobot`` datagram (the controller's side; used by the twin)."""
    msg = egm_pb.EgmRobot()
    msg.header.seqno = seqno & 0xFFFFFFFF
    msg.header.tm = tm & 0xFFFFFFFF
    msg.header.mtype = egm_pb.MSGTYPE_DATA
    _set_pose(msg.feedBack.cartesian, position, quat)
    _set_pose(msg.planned.cartesian, planned_position, planned_quat)
    msg.motorState.state = motor_state
    msg.mciState.state = mci_state
    msg.rapidExecState.state = rapid_state
    msg.mciConvergenceMet = convergence
    msg.utilizationRate = utilization
    return msg.SerializeToString()


def encode_sensor(seqno: int, tm: int, position: ArrayLike, quat: ArrayLike) -> bytes:
    """An ``EgmSensor`` datagram with the planned Cartesian set-point (m in, mm on the wire)."""
    msg = egm_pb.EgmSensor()
    msg.header.seqno = seqno & 0xFFFFFFFF
    msg.header.tm = tm & 0xFFFFFFFF
    msg.header.mtype = egm_pb.MSGTYPE_CORRECTION
    _set_pose(msg.planned.cartesian, position, quat)
    return msg.SerializeToString()


def decode_sensor(data: bytes) -> SensorMessage:
    """Parse and check an ``EgmSensor`` (the controller's side); raises :class:`MalformedDatagram`."""
    try:
        msg = egm_pb.EgmSensor.FromString(data)
    except Exception as error:  # noqa: BLE001
        raise MalformedDatagram(f"EgmSensor does not parse: {error}") from error
    if not msg.HasField("header") or msg.header.mtype != egm_pb.MSGTYPE_CORRECTION:
        raise MalformedDatagram("EgmSensor without a correction header")
    pose = _pose_tuple(msg.planned.cartesian) if msg.HasField("planned") else None
    if pose is None:
        raise MalformedDatagram("EgmSensor without a valid planned pose")
    return SensorMessage(msg.header.seqno, msg.header.tm, np.array(pose[0]), np.array(pose[1]))


# ---------------------------------------------------------------------- shared memory
class _Cmd:
    """Layout of the env -> worker block."""

    SEQ, MODE, HEARTBEAT, MOTION_ID, T_START, DURATION = 0, 1, 2, 3, 4, 5
    START_P, START_Q, GOAL_P, GOAL_Q = slice(6, 9), slice(9, 13), slice(13, 16), slice(16, 20)
    CLEAR_ID, DRY_RUN, MAIN_BEAT, WATCH = 20, 21, 22, 23
    SIZE = 24


class _Ft:
    """Layout of the env's F/T thread -> worker block (what the worker watches between the env's steps)."""

    SEQ, T_HEALTHY, FAULT_RECORDS, FAULT_STATUS, LEVEL = 0, 1, 2, 3, 4
    SIZE = 5


#: what the worker watches (bits of the WATCH command)
WATCH_FT, WATCH_WRENCH, WATCH_BEAT = 1, 2, 4
#: wrench levels the env reports
LEVEL_NONE, LEVEL_HOLD, LEVEL_RETREAT = 0, 1, 2


class _St:
    """Layout of the worker -> env block."""

    SEQ, T_RX, SEQNO, TM = 0, 1, 2, 3
    FB_P, FB_Q, PL_P, PL_Q = slice(4, 7), slice(7, 11), slice(11, 14), slice(14, 18)
    MOTOR, MCI, RAPID, CONVERGENCE = 18, 19, 20, 21
    CMD_P, CMD_Q = slice(22, 25), slice(25, 29)
    RX_COUNT, TX_COUNT, MALFORMED, MISSED, LATE = 29, 30, 31, 32, 33
    FAULT, PROC, PROC_MAX, MOTION_ID, PROGRESS, INITIALIZED = 34, 35, 36, 37, 38, 39
    T_FIRST, LIMITED, RESYNCS, CLEAR_ID, T_ALIVE, HAS_PLANNED, FT_STATUS, FOREIGN = 40, 41, 42, 43, 44, 45, 46, 47
    LOST_MOTION, LOST_MOTIONS = 48, 49
    SIZE = 50


#: worker fault codes
FAULTS = {1: "commanded_pose_unsafe", 2: "measured_pose_unsafe", 3: "command_timeout", 4: "setpoint_unsafe",
          5: "ft_timeout", 6: "ft_status", 7: "wrench_hold", 8: "wrench_retreat"}


def _seq_write(block: Any, values: list[float]) -> None:
    block[0] += 1.0
    block[1:len(values) + 1] = values
    block[0] += 1.0


def _seq_read(block: Any, fallback: list[float] | None = None, tries: int = 50) -> list[float]:
    """A consistent copy of a seqlocked block; ``fallback`` if the writer is mid-write for too long.

    The worker never waits on the env: a writer preempted mid-write (a normal-priority
    thread under a real-time reader) yields the previous copy for this cycle.
    """
    for attempt in range(tries):
        s1 = block[0]
        if s1 % 2.0 == 0.0:
            values = block[:]
            if block[0] == s1:
                return values
        if attempt > 3:
            time.sleep(0)
    if fallback is not None:
        return fallback
    deadline = time.monotonic() + 0.5
    while time.monotonic() < deadline:
        s1 = block[0]
        if s1 % 2.0 == 0.0:
            values = block[:]
            if block[0] == s1:
                return values
        time.sleep(0.0002)
    raise RuntimeError("shared block stayed locked for 0.5 s (its writer died mid-write?)")


# ---------------------------------------------------------------------- worker
def _worker_main(config: EgmConfig, safety: CycleLimits, egm_from_task: list[float], cmd_block: Any,
                 status_block: Any, ft_block: Any, ready: Any, stop: Any, log_path: str | None,
                 parent_pid: int) -> None:
    """The EGM loop (runs in its own process; see the module docstring)."""
    try:
        scheduling = set_realtime(config.realtime_priority)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((config.host, config.port))
        sock.settimeout(0.02)
    except Exception as error:  # noqa: BLE001  (reported to the parent)
        ready.send(("error", repr(error)))
        return
    ready.send(("ok", sock.getsockname()[1], scheduling))
    log = DatagramLog(log_path)
    task_from_egm = Pose.from_values(egm_from_task).inverse()
    try:
        _worker_loop(config, safety, task_from_egm, sock, cmd_block, status_block, ft_block, stop, log, parent_pid)
    finally:
        sock.close()
        log.close()


def _worker_loop(config: EgmConfig, safety: CycleLimits, task_from_egm: Pose, sock: socket.socket, cmd_block: Any,
                 status_block: Any, ft_block: Any, stop: Any, log: DatagramLog, parent_pid: int) -> None:
    st = [0.0] * (_St.SIZE - 1)  # the status values without the seq slot
    o = -1  # status index offset (st excludes slot 0)
    buffer = bytearray(4096)
    view = memoryview(buffer)
    tp: Vec = tuple(float(v) for v in task_from_egm.position)  # type: ignore[assignment]
    tq: Quat = tuple(float(v) for v in task_from_egm.quat)  # type: ignore[assignment]
    limits = PoseLimits(safety)
    max_t, max_r = safety.max_cycle_translation, safety.max_cycle_rotation
    cmd_p: Vec = (0.0, 0.0, 0.0)
    cmd_q: Quat = (1.0, 0.0, 0.0, 0.0)
    sent: tuple[Vec, Quat] | None = None  # the last set-point that went out
    fb_last: tuple[Vec, Quat] | None = None  # the last accepted measured pose
    max_v, max_w = config.max_feedback_speed, config.max_feedback_angular_speed
    initialized = False
    last_seqno: int | None = None
    last_rx = -math.inf
    fault = 0
    clear_applied = 0.0
    motion_applied = 0.0  # motion id being executed
    motion_cancelled = True
    motion_done = True  # the motion applied has arrived (its last set-point went out)
    out_seq = 0
    rx = tx = malformed = missed = late = limited = resyncs = lost_motions = 0
    proc_max = 0.0
    last_alive_check = time.monotonic()
    last_cmd = _seq_read(cmd_block)
    last_ft = _seq_read(ft_block)
    try:
        controller_host = socket.gethostbyname(config.controller_host)
    except OSError:
        controller_host = config.controller_host
    controller: tuple[str, int] | None = None  # the pinned sender
    foreign = 0
    ft_faults_cleared = last_ft[_Ft.FAULT_RECORDS]  # faulty F/T records seen before the last clear
    ft_status = 0
    was_limited = False
    C = _Cmd

    def task_pose(p: Vec, q: Quat) -> tuple[Vec, Quat]:
        r = qrot(tq, p)
        return (tp[0] + r[0], tp[1] + r[1], tp[2] + r[2]), qmul(tq, q)

    while not stop.is_set():
        try:
            n, address = sock.recvfrom_into(buffer)
        except OSError:  # timeout included
            n = -1
        now = time.monotonic()
        if n < 0 or now - last_alive_check > 0.5:
            last_alive_check = now
            cmd = last_cmd = _seq_read(cmd_block, last_cmd)
            if now - cmd[C.HEARTBEAT] > config.orphan_timeout:
                return  # the env is gone
            try:
                os.kill(parent_pid, 0)
            except OSError:
                return
            st[_St.T_ALIVE + o] = now
            _seq_write(status_block, st)
            if n < 0:
                continue
        t0 = time.perf_counter()
        data = bytes(view[:n])
        sender = (address[0], address[1])
        if sender[0] != controller_host or (controller is not None and sender != controller
                                            and now - last_rx <= config.resync_after):
            log.write(EGM, RX, data, now)
            foreign += 1
            st[_St.FOREIGN + o] = foreign
            _seq_write(status_block, st)
            continue
        try:
            seqno, tm, fb_p, fb_q, planned, motor, mci, rapid, convergence = _decode_robot_fast(data)
        except MalformedDatagram:
            log.write(EGM, RX, data, now)
            malformed += 1
            st[_St.MALFORMED + o] = malformed
            _seq_write(status_block, st)
            continue
        if last_seqno is not None and now - last_rx <= config.resync_after:  # after a silence: a new session
            delta = sequence_delta(seqno, last_seqno)
            if -REORDER_WINDOW < delta <= 0:
                log.write(EGM, RX, data, now)
                late += 1
                st[_St.LATE + o] = late
                _seq_write(status_block, st)
                continue
            if 0 < delta <= MAX_GAP:
                missed += delta - 1
        if fb_last is not None:  # a jump the robot cannot make in the elapsed time: a corrupted datagram
            reach = max(now - last_rx, EGM_CYCLE)
            dx, dy, dz = fb_p[0] - fb_last[0][0], fb_p[1] - fb_last[0][1], fb_p[2] - fb_last[0][2]
            if dx * dx + dy * dy + dz * dz > (max_v * reach) ** 2 or qangle(fb_q, fb_last[1]) > max_w * reach:
                log.write(EGM, RX, data, now)
                malformed += 1
                st[_St.MALFORMED + o] = malformed
                _seq_write(status_block, st)
                continue
        fb_last = (fb_p, fb_q)
        controller = sender
        last_seqno = seqno
        rx += 1
        cmd = last_cmd = _seq_read(cmd_block, last_cmd, tries=8)
        ft = last_ft = _seq_read(ft_block, last_ft, tries=8)
        if cmd[C.CLEAR_ID] != clear_applied:
            clear_applied = cmd[C.CLEAR_ID]
            fault = 0
            ft_faults_cleared = ft[_Ft.FAULT_RECORDS]
        running = motor == egm_pb.MOTORS_ON and mci == egm_pb.MCI_RUNNING
        resync = not initialized or not running or now - last_rx > config.resync_after
        if resync:
            if initialized and running:
                resyncs += 1
            # a motion that a resync cancels (one under way, or commanded during the gap) never arrives:
            # say which, so that the env knows its commanded pose is not the robot's
            if initialized and cmd[C.MODE] == 1.0 and cmd[C.MOTION_ID] > 0 and (
                    cmd[C.MOTION_ID] != motion_applied or not (motion_cancelled or motion_done)):
                lost_motions += 1
                st[_St.LOST_MOTION + o], st[_St.LOST_MOTIONS + o] = cmd[C.MOTION_ID], lost_motions
            cmd_p, cmd_q = fb_p, fb_q
            initialized = True
            motion_cancelled = True
            motion_applied = cmd[C.MOTION_ID]
        last_rx = now
        if cmd[C.MOTION_ID] != motion_applied:
            motion_applied = cmd[C.MOTION_ID]
            motion_cancelled = motion_done = False
        # what must hold at all times, also while the env's main thread is elsewhere (the agent thinking, or hung)
        watch = int(cmd[C.WATCH])
        if running and not fault and watch:
            if watch & WATCH_FT and ft[_Ft.FAULT_RECORDS] > ft_faults_cleared:
                fault, ft_status = 6, int(ft[_Ft.FAULT_STATUS])
            elif watch & WATCH_FT and now - ft[_Ft.T_HEALTHY] > safety.ft_timeout:
                fault = 5
            elif watch & WATCH_WRENCH and ft[_Ft.LEVEL] >= LEVEL_HOLD:
                fault = 8 if ft[_Ft.LEVEL] >= LEVEL_RETREAT else 7
        # the set-point for this cycle
        progress = 1.0
        catching_up, was_limited = was_limited, False  # last cycle's set-point fell short of the motion
        moving = running and not fault and not motion_cancelled and cmd[C.MODE] == 1.0 and cmd[C.DRY_RUN] == 0.0
        if moving:
            duration = cmd[C.DURATION]
            progress = 1.0 if duration <= 0 else min(1.0, max(0.0, (now - cmd[C.T_START]) / duration))
            if (watch & WATCH_BEAT and (progress < 1.0 or catching_up)
                    and now - cmd[C.MAIN_BEAT] > safety.command_timeout):
                fault = 3  # a motion still under way and the env's main thread silent: hold
            else:
                s0, g0 = C.START_P.start, C.GOAL_P.start
                desired_p = (cmd[s0] + progress * (cmd[g0] - cmd[s0]),
                             cmd[s0 + 1] + progress * (cmd[g0 + 1] - cmd[s0 + 1]),
                             cmd[s0 + 2] + progress * (cmd[g0 + 2] - cmd[s0 + 2]))
                desired_q = slerp(tuple(cmd[C.START_Q]), tuple(cmd[C.GOAL_Q]), progress)  # type: ignore[arg-type]
                next_p, next_q, was_limited = rate_limit(cmd_p, cmd_q, desired_p, desired_q, max_t, max_r)
                limited += was_limited
                if limits.ok(*task_pose(next_p, next_q)):
                    cmd_p, cmd_q = next_p, next_q
                    motion_done = progress >= 1.0 and not was_limited
                else:
                    fault = 1
        # every pose that goes out passes the limits, whatever produced it: a resync holds where the robot
        # is only if that lies within the measured margins; otherwise the box and cone, and one cycle's move
        if resync or sent is None:
            safe = limits.ok(*task_pose(cmd_p, cmd_q), measured=True)
        else:
            (sp, sq) = sent
            ex, ey, ez = cmd_p[0] - sp[0], cmd_p[1] - sp[1], cmd_p[2] - sp[2]
            safe = (limits.ok(*task_pose(cmd_p, cmd_q)) and ex * ex + ey * ey + ez * ez <= (max_t + 1e-9) ** 2
                    and qangle(cmd_q, sq) <= max_r + 1e-9)
        log.write(EGM, RX, data, now)
        if safe:
            out_seq += 1
            reply = encode_sensor(out_seq, tm, cmd_p, cmd_q)
            try:
                sock.sendto(reply, controller)
                tx += 1
            except OSError:
                pass
            sent = (cmd_p, cmd_q)
            log.write(EGM, TX, reply)
        else:  # say nothing: the controller's own EGM supervision stops the robot
            fault = 4
            if sent is not None:
                cmd_p, cmd_q = sent
            else:
                initialized = False
        proc = time.perf_counter() - t0
        proc_max = max(proc_max, proc)
        # the measured pose
        if running and not limits.ok(*task_pose(fb_p, fb_q), measured=True):
            fault = fault or 2
        st[_St.T_RX + o] = now
        if rx == 1:
            st[_St.T_FIRST + o] = now
        st[_St.SEQNO + o], st[_St.TM + o] = seqno, tm
        st[_St.FB_P.start + o:_St.FB_P.stop + o] = fb_p
        st[_St.FB_Q.start + o:_St.FB_Q.stop + o] = fb_q
        if planned is not None:
            st[_St.PL_P.start + o:_St.PL_P.stop + o] = planned[0]
            st[_St.PL_Q.start + o:_St.PL_Q.stop + o] = planned[1]
            st[_St.HAS_PLANNED + o] = 1.0
        st[_St.MOTOR + o], st[_St.MCI + o], st[_St.RAPID + o] = motor, mci, rapid
        st[_St.CONVERGENCE + o] = float(convergence)
        st[_St.CMD_P.start + o:_St.CMD_P.stop + o] = cmd_p
        st[_St.CMD_Q.start + o:_St.CMD_Q.stop + o] = cmd_q
        st[_St.RX_COUNT + o], st[_St.TX_COUNT + o], st[_St.MALFORMED + o] = rx, tx, malformed
        st[_St.MISSED + o], st[_St.LATE + o], st[_St.LIMITED + o], st[_St.RESYNCS + o] = missed, late, limited, resyncs
        st[_St.FAULT + o], st[_St.PROC + o], st[_St.PROC_MAX + o] = fault, proc, proc_max
        st[_St.MOTION_ID + o] = motion_applied
        st[_St.PROGRESS + o] = progress if moving else 1.0
        st[_St.INITIALIZED + o], st[_St.CLEAR_ID + o], st[_St.T_ALIVE + o] = 1.0, clear_applied, now
        st[_St.FT_STATUS + o] = ft_status
        _seq_write(status_block, st)


# ---------------------------------------------------------------------- env side
@dataclass(frozen=True)
class EgmStatus:
    """A snapshot of the worker's state; poses in the task frame (m, quaternion w first)."""

    time: float  # monotonic time of the last accepted EgmRobot (-inf before the first)
    age: float  # s since then, at the snapshot
    seqno: int
    position: Array  # measured (feedback)
    quat: Array
    planned_position: Array | None
    planned_quat: Array | None
    commanded_position: Array  # the last set-point sent
    commanded_quat: Array
    motor_state: int
    mci_state: int
    rapid_state: int
    received: int
    sent: int
    malformed: int
    missed: int
    late: int
    rate_limited: int
    resyncs: int
    fault: str | None
    proc_time: float
    max_proc_time: float
    motion_id: int
    progress: float
    initialized: bool
    worker_age: float  # s since the worker last showed it is alive
    cleared: int  # the last fault clear the worker applied (see :meth:`EgmClient.clear_fault`)
    ft_status: int  # the F/T status word behind an ``ft_status`` fault
    foreign: int  # datagrams from anyone but the controller, dropped
    lost_motion: int  # id of the last motion a resync after an EGM gap cancelled (0: none)
    lost_motions: int  # how many motions were so cancelled

    @property
    def running(self) -> bool:
        """Motors on and EGM running."""
        return self.motor_state == egm_pb.MOTORS_ON and self.mci_state == egm_pb.MCI_RUNNING

    def counters(self) -> dict[str, int]:
        return {"received": self.received, "sent": self.sent, "malformed": self.malformed, "missed": self.missed,
                "late": self.late, "rate_limited": self.rate_limited, "resyncs": self.resyncs,
                "foreign": self.foreign, "lost_motions": self.lost_motions}


_CONTEXT: Any = None


def _context() -> Any:
    """A forkserver context that preloads this module: a worker starts in milliseconds."""
    global _CONTEXT
    if _CONTEXT is None:
        methods = mp.get_all_start_methods()
        _CONTEXT = mp.get_context("forkserver" if "forkserver" in methods else "spawn")
        if "forkserver" in methods:
            _CONTEXT.set_forkserver_preload(["suction_gym.hardware.drivers.egm"])
    return _CONTEXT


class EgmClient:
    """The env's handle on the EGM worker process.

    Args:
        config: socket and worker settings.
        safety: limits the worker enforces per cycle.
        egm_from_task: pose of the task frame in the EGM (correction) frame.
        log_path: the worker's datagram log, or None.
        dry_run: the worker never moves the set-point (it answers with the held pose).
    """

    def __init__(self, config: EgmConfig, safety: CycleLimits, egm_from_task: Pose,
                 log_path: str | Path | None = None, dry_run: bool = False) -> None:
        self.config = config
        self.safety = safety
        self.egm_from_task = egm_from_task
        self._task_from_egm = egm_from_task.inverse()
        self.log_path = str(log_path) if log_path is not None else None
        self.dry_run = dry_run
        ctx = _context()
        self._cmd = RawArray("d", _Cmd.SIZE)
        self._status = RawArray("d", _St.SIZE)
        self._ft = RawArray("d", _Ft.SIZE)
        self._ft_values = [0.0] * (_Ft.SIZE - 1)
        self._cmd_values = [0.0] * (_Cmd.SIZE - 1)
        self._cmd_values[_Cmd.DRY_RUN - 1] = 1.0 if dry_run else 0.0
        self._cmd_values[_Cmd.HEARTBEAT - 1] = self._cmd_values[_Cmd.MAIN_BEAT - 1] = time.monotonic()
        _seq_write(self._cmd, self._cmd_values)
        self._stop = ctx.Event()
        self._process: Any = None
        self._ctx = ctx
        self.port: int | None = None
        self.scheduling = ""
        self._lock = threading.Lock()
        self._beat_stop = threading.Event()
        self._beat_thread: threading.Thread | None = None
        self._motion_id = 0
        self._clear_id = 0

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Start the worker and wait until its socket is bound."""
        if self._process is not None:
            return
        # beat from now on: a worker that comes up slowly (a loaded machine, a cold forkserver) must not
        # find a stale heartbeat and take the env for gone
        self._beat_stop.clear()
        self._write(HEARTBEAT=time.monotonic())
        self._beat_thread = threading.Thread(target=self._beat, name="egm-heartbeat", daemon=True)
        self._beat_thread.start()
        parent, child = self._ctx.Pipe(duplex=False)
        self._process = self._ctx.Process(
            target=_worker_main, name="egm-worker", daemon=True,
            args=(self.config, self.safety, self.egm_from_task.as_values(), self._cmd, self._status, self._ft, child,
                  self._stop, self.log_path, os.getpid()))
        with starting_child():
            self._process.start()
        child.close()
        if not parent.poll(self.config.start_timeout):
            self.stop()
            raise RuntimeError(f"the EGM worker did not start within {self.config.start_timeout} s")
        message = parent.recv()
        parent.close()
        if message[0] != "ok":
            self.stop()
            raise RuntimeError(f"the EGM worker failed to bind {self.config.host}:{self.config.port}: {message[1]}")
        self.port, self.scheduling = int(message[1]), str(message[2])

    def _beat(self) -> None:
        while not self._beat_stop.wait(0.02):
            self._write(HEARTBEAT=time.monotonic())

    def stop(self, timeout: float = 2.0) -> None:
        """Stop answering (the controller's EGM then times out and stops the robot)."""
        self._beat_stop.set()
        if self._beat_thread is not None:
            self._beat_thread.join(timeout=1.0)
            self._beat_thread = None
        self._stop.set()
        if self._process is not None:
            self._process.join(timeout)
            if self._process.is_alive():
                self._process.terminate()
                self._process.join(1.0)
            if self._process.is_alive():
                self._process.kill()
                self._process.join(1.0)
            self._process = None

    @property
    def alive(self) -> bool:
        return self._process is not None and self._process.is_alive()

    @property
    def address(self) -> tuple[str, int]:
        host = self.config.host if self.config.host not in ("0.0.0.0", "") else "127.0.0.1"
        return host, int(self.port or 0)

    # ------------------------------------------------------------------ commands
    def _write(self, **fields: Any) -> None:
        with self._lock:
            values = self._cmd_values
            for name, value in fields.items():
                index = getattr(_Cmd, name)
                if isinstance(index, slice):
                    values[index.start - 1:index.stop - 1] = [float(v) for v in value]
                else:
                    values[index - 1] = float(value)
            _seq_write(self._cmd, values)

    def move(self, start_position: ArrayLike, start_quat: ArrayLike, goal_position: ArrayLike, goal_quat: ArrayLike,
             duration: float) -> int:
        """Stream a motion (task frame) from start to goal over ``duration`` s, from now; returns its id."""
        start = self.egm_from_task * Pose(np.asarray(start_position, dtype=np.float64), quat_normalize(start_quat))
        goal = self.egm_from_task * Pose(np.asarray(goal_position, dtype=np.float64), quat_normalize(goal_quat))
        self._motion_id += 1
        self._write(START_P=start.position, START_Q=start.quat, GOAL_P=goal.position, GOAL_Q=goal.quat,
                    DURATION=max(0.0, duration), T_START=time.monotonic(), MODE=1, MOTION_ID=self._motion_id,
                    MAIN_BEAT=time.monotonic())
        return self._motion_id

    def hold(self) -> None:
        """Freeze the set-point where it is."""
        self._write(MODE=0, MAIN_BEAT=time.monotonic())

    def beat(self) -> None:
        """Show the worker that the env's main thread is alive (a motion under way holds without it)."""
        self._write(MAIN_BEAT=time.monotonic())

    def watch(self, ft: bool, wrench: bool, beat: bool | None = None) -> None:
        """What the worker holds on by itself, every cycle: a stale or faulty F/T stream, the wrench levels,
        and (``beat``, by default with ``ft``) a silent main thread while a motion is under way."""
        beat = ft if beat is None else beat
        self._write(WATCH=(WATCH_FT if ft else 0) | (WATCH_WRENCH if wrench else 0) | (WATCH_BEAT if beat else 0))

    def report_ft(self, healthy_time: float, fault_records: int, fault_status: int, level: int) -> None:
        """The F/T stream's state for the worker (from the thread that receives it).

        Args:
            healthy_time: monotonic time of the last healthy record.
            fault_records: records with a non-zero status so far (the worker faults when it grows).
            fault_status: the status word of the last of them.
            level: the wrench's level now, ``LEVEL_NONE``, ``LEVEL_HOLD`` or ``LEVEL_RETREAT``.
        """
        values = self._ft_values
        values[0], values[1], values[2], values[3] = healthy_time, fault_records, fault_status, level
        _seq_write(self._ft, values)

    def clear_fault(self) -> int:
        """Ask the worker to drop its latched fault (applied with the next EgmRobot); returns the request's id."""
        self._clear_id += 1
        self._write(CLEAR_ID=self._clear_id)
        return self._clear_id

    # ------------------------------------------------------------------ state
    def status(self) -> EgmStatus:
        """The latest state, poses in the task frame."""
        v = _seq_read(self._status)
        now = time.monotonic()
        t_rx = v[_St.T_RX] if v[_St.RX_COUNT] > 0 else -math.inf

        def pose(ps: slice, qs: slice) -> tuple[Array, Array]:
            q = np.asarray(v[qs])
            if not np.any(q):
                q = np.array([1.0, 0.0, 0.0, 0.0])
            out = self._task_from_egm * Pose(np.asarray(v[ps]), q / np.linalg.norm(q))
            return out.position, out.quat

        fb_p, fb_q = pose(_St.FB_P, _St.FB_Q)
        cmd_p, cmd_q = pose(_St.CMD_P, _St.CMD_Q)
        planned = pose(_St.PL_P, _St.PL_Q) if v[_St.HAS_PLANNED] else (None, None)
        fault_code = int(v[_St.FAULT])
        return EgmStatus(
            time=t_rx, age=now - t_rx, seqno=int(v[_St.SEQNO]), position=fb_p, quat=fb_q,
            planned_position=planned[0], planned_quat=planned[1], commanded_position=cmd_p, commanded_quat=cmd_q,
            motor_state=int(v[_St.MOTOR]), mci_state=int(v[_St.MCI]), rapid_state=int(v[_St.RAPID]),
            received=int(v[_St.RX_COUNT]), sent=int(v[_St.TX_COUNT]), malformed=int(v[_St.MALFORMED]),
            missed=int(v[_St.MISSED]), late=int(v[_St.LATE]), rate_limited=int(v[_St.LIMITED]),
            resyncs=int(v[_St.RESYNCS]), fault=FAULTS.get(fault_code) if fault_code else None,
            proc_time=v[_St.PROC], max_proc_time=v[_St.PROC_MAX], motion_id=int(v[_St.MOTION_ID]),
            progress=v[_St.PROGRESS], initialized=bool(v[_St.INITIALIZED]),
            worker_age=now - v[_St.T_ALIVE] if v[_St.T_ALIVE] else math.inf, cleared=int(v[_St.CLEAR_ID]),
            ft_status=int(v[_St.FT_STATUS]), foreign=int(v[_St.FOREIGN]), lost_motion=int(v[_St.LOST_MOTION]),
            lost_motions=int(v[_St.LOST_MOTIONS]),
        )

    def wait(self, predicate: Any, timeout: float, poll: float = 0.002) -> EgmStatus | None:
        """Poll the status until ``predicate(status)``; None on timeout."""
        deadline = time.monotonic() + timeout
        while True:
            status = self.status()
            if predicate(status):
                return status
            if time.monotonic() > deadline:
                return None
            time.sleep(poll)
