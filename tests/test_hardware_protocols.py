"""Wire formats of the hardware drivers: RDT, netftapi2.xml, EGM protobuf; parsers fuzzed; UDP clients on loopback."""

from __future__ import annotations

import random
import re
import socket
import struct
import time
from pathlib import Path

import numpy as np
import pytest

from suction_gym.hardware.drivers import egm_pb
from suction_gym.hardware.drivers.egm import (
    EgmClient,
    EgmConfig,
    decode_robot,
    decode_sensor,
    encode_robot,
    encode_sensor,
)
from suction_gym.hardware.drivers.egm_cycle import PoseLimits
from suction_gym.hardware.drivers.egm_cycle import rate_limit as rate_limit_scalar
from suction_gym.hardware.drivers.egm_cycle import slerp as slerp_scalar
from suction_gym.hardware.drivers.netft import (
    CMD_SET_SOFTWARE_BIAS,
    CMD_START_REALTIME,
    CMD_STOP,
    STATUS_SATURATION,
    NetFTCalibration,
    NetFTClient,
    NetFTError,
    RdtRecord,
    describe_status,
    pack_request,
    parse_records,
    parse_request,
)
from suction_gym.hardware.drivers.netutil import MalformedDatagram, sequence_delta
from suction_gym.hardware.geometry import Pose, quat_normalize, quat_slerp
from suction_gym.hardware.log import EGM, RDT, RX, TX, DatagramLog, read_datagrams
from suction_gym.hardware.real.safety import SafetyConfig, check_pose, rate_limit

FUZZ_SEED = 20240607
FUZZ_CASES = 3000

XML = """<?xml version="1.0"?><netft><setserial>FT1</setserial><cfgcpf>1000000</cfgcpf><cfgcpt>1000</cfgcpt>
<scfgfu>N</scfgfu><scfgtu>N-mm</scfgtu></netft>"""


def _random_pose(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(-0.5, 0.5, 3), quat_normalize(rng.normal(size=4))


# ---------------------------------------------------------------------- RDT
def test_rdt_request_is_8_bytes_big_endian_with_header_0x1234() -> None:
    assert pack_request(CMD_START_REALTIME, 0) == bytes.fromhex("1234000200000000")
    assert pack_request(CMD_STOP) == bytes.fromhex("1234000000000000")
    assert pack_request(CMD_SET_SOFTWARE_BIAS, 7) == bytes.fromhex("1234004200000007")
    assert parse_request(pack_request(CMD_START_REALTIME, 5)) == (CMD_START_REALTIME, 5)
    with pytest.raises(MalformedDatagram, match="header"):
        parse_request(struct.pack(">HHI", 0x4321, 2, 0))
    with pytest.raises(MalformedDatagram, match="bytes"):
        parse_request(pack_request(2) + b"\x00")


def test_rdt_record_is_36_bytes_III6i() -> None:
    record = RdtRecord(7, 1234, 0, (1, -2, 3, -4, 5, -2**31))
    data = record.pack()
    assert len(data) == 36 and data == struct.pack(">III6i", 7, 1234, 0, 1, -2, 3, -4, 5, -2**31)
    assert parse_records(data) == [record]
    assert parse_records(data + data) == [record, record]  # buffered mode packs several
    for bad in (b"", data[:35], data + b"\x00"):
        with pytest.raises(MalformedDatagram):
            parse_records(bad)


def test_status_word_names_saturation_and_error_bits() -> None:
    assert describe_status(0) == "healthy"
    assert "saturation" in describe_status(STATUS_SATURATION)
    text = describe_status(STATUS_SATURATION | 1 << 31 | 1)
    assert "saturation" in text and "0,31" in text


def test_sequence_delta_wraps_around_32_bits() -> None:
    assert sequence_delta(5, 4) == 1
    assert sequence_delta(0, 0xFFFFFFFF) == 1
    assert sequence_delta(3, 0xFFFFFFFE) == 5
    assert sequence_delta(4, 5) == -1
    assert sequence_delta(0xFFFFFFFF, 2) == -3


def test_calibration_from_netftapi2_xml_converts_counts_to_si() -> None:
    cal = NetFTCalibration.from_xml(XML)
    assert (cal.counts_per_force, cal.counts_per_torque, cal.force_unit, cal.torque_unit) == (1e6, 1e3, "N", "N-mm")
    np.testing.assert_allclose(cal.to_si((1_000_000, -500_000, 0, 1000, -2000, 0)), [1.0, -0.5, 0.0, 1e-3, -2e-3, 0.0])
    wrench = np.array([1.5, -2.25, 10.0, 0.01, -0.2, 0.003])
    np.testing.assert_allclose(cal.to_si(cal.to_counts(wrench)), wrench, atol=1e-6)
    imperial = NetFTCalibration.from_xml("<netft><cfgcpf>10</cfgcpf><cfgcpt>10</cfgcpt><cfgfu>1</cfgfu>"
                                         "<cfgtu>1</cfgtu></netft>")  # older firmware: unit codes
    assert (imperial.force_unit, imperial.torque_unit) == ("lbf", "lbf-in")
    np.testing.assert_allclose(imperial.to_si((10, 0, 0, 10, 0, 0))[[0, 3]], [4.4482216152605, 0.1129848290276167])
    for bad in ("not xml", "<netft><cfgcpt>1</cfgcpt></netft>", "<netft><cfgcpf>1</cfgcpf><cfgcpt>1</cfgcpt>"
                "<scfgfu>furlong</scfgfu></netft>"):
        with pytest.raises(NetFTError):
            NetFTCalibration.from_xml(bad)


def test_fuzz_rdt_parsers_raise_only_malformed() -> None:
    rng = random.Random(FUZZ_SEED)
    accepted = 0
    for _ in range(FUZZ_CASES):
        data = rng.randbytes(rng.choice([rng.randrange(0, 80), 8, 36, 72]))
        for parser in (parse_records, parse_request):
            try:
                parser(data)
                accepted += 1
            except MalformedDatagram:
                pass
    assert accepted > 0  # right-sized random bytes are valid records: the status word judges them


# ---------------------------------------------------------------------- EGM protobuf
def test_descriptor_matches_the_shipped_proto_subset() -> None:
    """Field numbers and names of the code-built descriptor equal egm_subset.proto's (ABB's numbers)."""
    text = (Path(egm_pb.__file__).parent / "egm_subset.proto").read_text()
    text = re.sub(r"//[^\n]*", "", text)
    in_proto: dict[str, dict[str, int]] = {}
    for name, body in re.findall(r"message (\w+)\s*\{(.*?)\n\}", text, flags=re.S):
        body = re.sub(r"enum \w+\s*\{.*?\}", "", body, flags=re.S)
        in_proto[name] = {f: int(n) for f, n in re.findall(r"(?:optional|required|repeated)\s+\w+\s+(\w+)\s*=\s*(\d+)",
                                                              body)}
    in_code = {m.name: {f.name: f.number for f in m.field} for m in egm_pb.file_descriptor().message_type}
    assert in_proto == in_code
    # spot checks against RobotWare's egm.proto
    assert in_code["EgmRobot"]["feedBack"] == 2 and in_code["EgmRobot"]["rapidExecState"] == 8
    assert in_code["EgmSensor"]["planned"] == 2 and in_code["EgmPose"]["orient"] == 2


def test_egm_messages_round_trip_in_mm_and_scalar_first_quaternions() -> None:
    rng = np.random.default_rng(1)
    p, q = _random_pose(rng)
    data = encode_robot(41, 1234, p, q, p + 0.01, q, egm_pb.MOTORS_ON, egm_pb.MCI_RUNNING, egm_pb.RAPID_RUNNING)
    raw = egm_pb.EgmRobot.FromString(data)
    assert raw.feedBack.cartesian.pos.x == pytest.approx(p[0] * 1e3)  # mm on the wire
    assert raw.feedBack.cartesian.orient.u0 == pytest.approx(q[0])  # u0 is the scalar part
    robot = decode_robot(data)
    assert (robot.seqno, robot.tm, robot.motor_state, robot.mci_state) == (41, 1234, 1, 3)
    np.testing.assert_allclose(robot.position, p, atol=1e-12)
    np.testing.assert_allclose(robot.quat, q, atol=1e-12)
    np.testing.assert_allclose(robot.planned_position, p + 0.01, atol=1e-12)
    sensor = decode_sensor(encode_sensor(9, 1234, p, q))
    assert (sensor.seqno, sensor.tm) == (9, 1234)
    np.testing.assert_allclose(sensor.position, p, atol=1e-12)
    assert egm_pb.EgmSensor.FromString(encode_sensor(9, 1, p, q)).header.mtype == egm_pb.MSGTYPE_CORRECTION


def test_fuzz_egm_parsers_raise_only_malformed() -> None:
    rng = random.Random(FUZZ_SEED)
    valid = encode_robot(1, 2, [0.1, 0.2, 0.3], [1, 0, 0, 0], [0.1, 0.2, 0.3], [1, 0, 0, 0], 1, 3, 2)
    for _ in range(FUZZ_CASES):
        kind = rng.random()
        if kind < 0.5:
            data = rng.randbytes(rng.randrange(0, 120))
        elif kind < 0.8:  # flipped bytes in a valid message
            buffer = bytearray(valid)
            for _ in range(rng.randrange(1, 4)):
                buffer[rng.randrange(len(buffer))] = rng.randrange(256)
            data = bytes(buffer)
        else:  # truncated
            data = valid[:rng.randrange(len(valid))]
        for parser in (decode_robot, decode_sensor):
            try:
                message = parser(data)
            except MalformedDatagram:
                continue
            assert np.all(np.isfinite(message.position)) and abs(np.linalg.norm(message.quat) - 1) < 1e-9


def test_worker_scalar_math_agrees_with_the_safety_module() -> None:
    rng = np.random.default_rng(2)
    safety = SafetyConfig()
    limits = PoseLimits(safety)
    for _ in range(300):
        p, q = _random_pose(rng)
        gp, gq = p + rng.normal(0, 0.002, 3), quat_normalize(q + rng.normal(0, 0.02, 4))
        a = rate_limit(safety, p, q, gp, gq)
        b = rate_limit_scalar(tuple(p), tuple(q), tuple(gp), tuple(gq), safety.max_cycle_translation,
                             safety.max_cycle_rotation)
        np.testing.assert_allclose(a[0], b[0], atol=1e-12)
        assert abs(abs(np.dot(a[1], b[1])) - 1) < 1e-12 and a[2] == b[2]
        s = rng.random()
        assert abs(abs(np.dot(quat_slerp(q, gq, s), slerp_scalar(tuple(q), tuple(gq), s))) - 1) < 1e-12
        box_p = rng.uniform(-0.15, 0.3, 3)
        for measured in (False, True):
            assert limits.ok(tuple(box_p), tuple(q), measured) == (check_pose(safety, box_p, q, measured) is None)


# ---------------------------------------------------------------------- UDP clients on loopback
def _wait(predicate, timeout: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()


def test_netft_client_counts_gaps_reordering_faults_and_malformed(tmp_path: Path) -> None:
    box = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    box.bind(("127.0.0.1", 0))
    box.settimeout(1.0)
    cal = NetFTCalibration(1e6, 1e3, "N", "N-mm")
    client = NetFTClient("127.0.0.1", box.getsockname()[1], cal, log=DatagramLog(tmp_path / "rdt.bin"))
    try:
        client.start_streaming()
        request, address = box.recvfrom(64)
        assert parse_request(request) == (CMD_START_REALTIME, 0)

        def send(seq: int, status: int = 0, fz: int = 2_000_000) -> None:
            box.sendto(RdtRecord(seq, seq, status, (0, 0, fz, 0, 0, 0)).pack(), address)

        for seq in (1, 2, 3, 6, 5, 7):  # 4 and 5 missing, 5 arrives late
            send(seq)
        box.sendto(b"\x00" * 35, address)
        box.sendto(b"garbage", address)
        send(8, status=STATUS_SATURATION)
        assert _wait(lambda: client.stats.received == 6 and client.stats.malformed == 2)
        stats = client.stats
        assert (stats.gaps, stats.missed, stats.late, stats.faults) == (1, 2, 1, 1)
        assert stats.last_status == STATUS_SATURATION
        samples, _ = client.latest(10)
        assert len(samples) == 6  # the faulty record is a sample too: it must not vanish from an average
        np.testing.assert_allclose(samples[:, 2], 2.0)
        client.set_software_bias()
        assert parse_request(box.recvfrom(64)[0])[0] == CMD_SET_SOFTWARE_BIAS
    finally:
        client.close()
    assert parse_request(box.recvfrom(64)[0])[0] == CMD_STOP  # close stops the stream
    box.close()
    logged = list(read_datagrams(tmp_path / "rdt.bin"))
    assert sum(d.direction == RX for d in logged) == 9 and sum(d.direction == TX for d in logged) == 3
    assert all(d.channel == RDT for d in logged)


def test_egm_worker_answers_each_robot_message_and_drops_malformed(tmp_path: Path) -> None:
    egm_from_task = Pose.from_values([0.35, -0.05, 0.12, 0.7071067811865476, 0, 0, 0.7071067811865476])
    client = EgmClient(EgmConfig(host="127.0.0.1", port=0, realtime_priority=None), SafetyConfig(), egm_from_task,
                       log_path=tmp_path / "egm.bin")
    client.start()
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.bind(("127.0.0.1", 0))
    robot.settimeout(0.5)
    start = egm_from_task * Pose(np.array([0.02, 0.0, 0.11]), np.array([0.0, 1.0, 0.0, 0.0]))
    try:
        def robot_message(seq: int, motors: int = egm_pb.MOTORS_ON) -> bytes:
            return encode_robot(seq, seq * 4, start.position, start.quat, start.position, start.quat, motors,
                                egm_pb.MCI_RUNNING, egm_pb.RAPID_RUNNING)

        rng = random.Random(FUZZ_SEED)
        answers = 0
        for seq in range(1, 41):
            robot.sendto(robot_message(seq), client.address)
            reply = decode_sensor(robot.recvfrom(4096)[0])
            answers += 1
            assert reply.tm == seq * 4  # echoes the controller's time stamp
            np.testing.assert_allclose(reply.position, start.position, atol=1e-9)  # holds where the robot is
            if seq % 10 == 0:
                for _ in range(5):
                    robot.sendto(rng.randbytes(rng.randrange(0, 60)), client.address)
                robot.sendto(robot_message(seq - 3), client.address)  # late: dropped
        with pytest.raises(TimeoutError):
            robot.recvfrom(4096)  # nothing answers garbage or late datagrams
        status = client.status()
        assert status.received == 40 and status.sent == 40 and status.malformed == 20 and status.late == 4
        np.testing.assert_allclose(status.position, [0.02, 0.0, 0.11], atol=1e-9)  # task frame
        assert status.running and status.fault is None
    finally:
        client.stop()
        robot.close()
    logged = [d for d in read_datagrams(tmp_path / "egm.bin") if d.channel == EGM]
    assert sum(d.direction == TX for d in logged) == 40 and sum(d.direction == RX for d in logged) == 64
    for d in logged:
        if d.direction == TX:
            decode_sensor(d.payload)  # every logged answer replays


def test_egm_worker_streams_a_motion_within_the_cycle_limits() -> None:
    safety = SafetyConfig(max_cycle_translation=0.0004)
    egm_from_task = Pose.identity()
    # a pause of this (normal-priority) test on a loaded machine must not read as a new EGM session, whose
    # resync restarts the set-point from the measured pose: this test is about the per-cycle limit
    config = EgmConfig(host="127.0.0.1", port=0, realtime_priority=None, resync_after=10.0)
    client = EgmClient(config, safety, egm_from_task)
    client.start()
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.bind(("127.0.0.1", 0))
    robot.settimeout(0.5)
    p0, q0 = np.array([0.02, 0.0, 0.11]), np.array([0.0, 1.0, 0.0, 0.0])
    try:
        positions = []
        for seq in range(1, 60):
            if seq == 3:
                client.move(p0, q0, p0 + [0.01, 0.0, 0.0], q0, duration=0.02)  # 10 mm in 20 ms: too fast
            robot.sendto(encode_robot(seq, seq, p0, q0, p0, q0, 1, 3, 2), client.address)
            positions.append(decode_sensor(robot.recvfrom(4096)[0]).position)
            time.sleep(0.004)
        steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
        assert steps.max() <= 0.0004 + 1e-9
        assert positions[-1][0] == pytest.approx(0.03, abs=1e-9)  # got there, within the limit
        assert client.status().rate_limited > 0
        # EGM not running (or motors off): no motion, the set-point follows the measured pose
        client.move(p0 + [0.01, 0.0, 0.0], q0, p0 + [0.02, 0.0, 0.0], q0, duration=0.02)
        for seq in range(60, 80):
            robot.sendto(encode_robot(seq, seq, p0, q0, p0, q0, egm_pb.MOTORS_ON, egm_pb.MCI_STOPPED, 2),
                         client.address)
            reply = decode_sensor(robot.recvfrom(4096)[0])
            np.testing.assert_allclose(reply.position, p0, atol=1e-12)
            time.sleep(0.004)
        assert not client.status().running
    finally:
        client.stop()
        robot.close()


def test_fast_decode_rejects_missing_required_fields() -> None:
    msg = egm_pb.EgmRobot()
    msg.header.seqno = 1
    msg.feedBack.cartesian.pos.x = 1.0  # no orientation
    with pytest.raises(MalformedDatagram):
        decode_robot(msg.SerializePartialToString())


def test_a_commanded_pose_on_the_box_edge_passes_within_round_off_only() -> None:
    """A set-point read back through the frame transforms sits an ulp or so past the edge: allowed; 1 um is not."""
    safety = SafetyConfig()
    limits = PoseLimits(safety)
    down = (0.0, 1.0, 0.0, 0.0)
    edge = (safety.workspace_max[0], 0.0, safety.workspace_max[2])
    for offset, inside in ((1e-16, True), (1e-12, True), (1e-6, False)):
        p = (edge[0] + offset, edge[1], edge[2] + offset)
        assert p[0] > edge[0] and p[2] > edge[2]
        assert limits.ok(p, down) is inside
        assert (check_pose(safety, p, down) is None) is inside


def test_a_motion_cancelled_by_a_resync_after_an_egm_gap_is_reported() -> None:
    """A gap longer than resync_after restarts the set-point from the measured pose: the motion is lost, and said."""
    safety = SafetyConfig()
    config = EgmConfig(host="127.0.0.1", port=0, realtime_priority=None, resync_after=0.05)
    client = EgmClient(config, safety, Pose.identity())
    client.start()
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.bind(("127.0.0.1", 0))
    robot.settimeout(0.5)
    p0, q0 = np.array([0.02, 0.0, 0.11]), np.array([0.0, 1.0, 0.0, 0.0])
    seq = 0

    def exchange(n: int) -> np.ndarray:
        nonlocal seq
        reply = None
        for _ in range(n):
            seq += 1
            robot.sendto(encode_robot(seq, seq, p0, q0, p0, q0, 1, 3, 2), client.address)
            reply = decode_sensor(robot.recvfrom(4096)[0])
            time.sleep(0.004)
        assert reply is not None
        return reply.position

    try:
        exchange(3)
        done = client.move(p0, q0, p0 + [0.002, 0.0, 0.0], q0, duration=0.01)
        exchange(15)  # arrives: not lost
        assert client.status().lost_motion != done and client.status().lost_motions == 0
        lost = client.move(p0 + [0.002, 0.0, 0.0], q0, p0 + [0.004, 0.0, 0.0], q0, duration=0.2)
        exchange(3)  # under way
        time.sleep(0.15)  # the controller falls silent longer than resync_after
        position = exchange(5)
        status = client.status()
        assert status.lost_motion == lost and status.lost_motions == 1 and status.resyncs == 1
        np.testing.assert_allclose(position, p0, atol=1e-12)  # restarted from the measured pose, stayed there
    finally:
        client.stop()
        robot.close()
