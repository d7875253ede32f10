"""Hardware safety holes (issue 13) driven through the twin's fault injection: each test fails on the old stack.

Missing fields and jumps in EgmRobot, foreign senders, single-record status errors,
faults between steps, the workspace edge, dry run and the smaller items. Timings are
not asserted here: ``scripts/measure_safety.py`` measures them for ``docs/safety.md``.
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import pytest

import suction_gym  # noqa: F401  (registers the envs)
from suction_gym.hardware.drivers.netft import STATUS_SATURATION
from suction_gym.hardware.geometry import Pose
from suction_gym.hardware.real.safety import check_pose
from suction_gym.hardware.twin import TwinProcess

# Real-time loopback runs against the twin: deselected by default (pyproject, docs/safety.md).
pytestmark = [pytest.mark.realtime, pytest.mark.usefixtures("realtime_scheduling", "frozen_collector")]

START_Z = 0.1107  # the light task's nominal wrist height
WATCHDOGS = {"egm_timeout": 0.15, "ft_timeout": 0.15}  # a shared machine's pauses: a little slack
SHARED_TWIN_RIG = {
    "safety": {"workspace_max": [0.20, 0.08, START_Z + 0.015], **WATCHDOGS},
    "episode": {"approach_speed": 0.05, "settle_time": 0.1, "sigint_handler": False},
}


def _set_points_task(twin: TwinProcess, since: float) -> list[Pose]:
    """The set-points the twin's controller received since ``since`` (monotonic), in the task frame."""
    task_from_egm = Pose.from_values(twin.rig.egm_from_task).inverse()
    return [task_from_egm * Pose(p, q) for t, p, q in list(twin.egm.sensor_poses) if t >= since]


# ---------------------------------------------------------------------- 1: malformed EgmRobot
@pytest.mark.parametrize("bad", [
    {"egm_missing": "feedBack.cartesian.pos.z"},  # reads as z = 0: 19 cm below the wrist, outside the box
    {"egm_missing": "feedBack.cartesian.orient.u0"},
    {"egm_jump": (0.0, 0.0, -0.19)},
    {"feedback_offset": (0.0, 0.0, -0.19)},  # a whole stream that says so: the resync pose is refused
], ids=["missing_z", "missing_u0", "jump_outside_box", "offset_stream"])
def test_a_malformed_egm_robot_after_a_gap_never_becomes_the_set_point(twin: TwinProcess, fresh: gym.Env,
                                                                        bad: dict) -> None:
    egm = fresh.unwrapped.egm
    safety = fresh.unwrapped.safety
    fresh.step(np.zeros(6))
    time.sleep(0.05)
    before = twin.robot_pose_task()[0]
    malformed = egm.status().malformed
    since = time.monotonic()
    twin.faults.egm_silence = True
    time.sleep(0.5)  # longer than egm.resync_after: the next EgmRobot starts a new session
    twin.faults.update(egm_silence=False, **bad)  # each EgmRobot first as a bad copy, then as it is
    time.sleep(0.15)
    twin.reset_faults()
    time.sleep(0.1)
    set_points = _set_points_task(twin, since)
    assert set_points, "the controller got no answer at all"
    for pose in set_points:  # every pose that went out passes the workspace and tilt limits
        assert check_pose(safety, pose.position, pose.quat) is None
    if "feedback_offset" in bad:
        assert egm.status().fault == "setpoint_unsafe"  # latched until the next reset
    else:
        assert egm.status().malformed > malformed  # counted and ignored
    np.testing.assert_allclose(twin.robot_pose_task()[0], before, atol=3e-3)  # the robot stayed (not 19 cm down)


def test_a_measured_pose_jumping_further_than_the_robot_can_move_is_ignored(twin: TwinProcess, fresh: gym.Env) -> None:
    egm = fresh.unwrapped.egm
    fresh.step(np.zeros(6))
    time.sleep(0.05)
    truth = twin.robot_pose_task()[0]
    malformed = egm.status().malformed
    twin.faults.egm_jump = (0.05, 0.0, 0.0)  # 5 cm sideways (inside the box) in one 4 ms cycle: 12 m/s
    seen = []
    deadline = time.monotonic() + 0.15
    while time.monotonic() < deadline:
        seen.append(egm.status().position)
        time.sleep(0.005)
    twin.faults.egm_jump = (0.0, 0.0, 0.0)
    np.testing.assert_allclose(seen, np.tile(truth, (len(seen), 1)), atol=1e-3)  # the env saw the true wrist
    assert egm.status().malformed > malformed
    _, _, terminated, _, info = fresh.step(np.zeros(6))
    assert not terminated, info["fault"]


# ---------------------------------------------------------------------- 4: safety between steps
@pytest.mark.parametrize(("fault", "expected"), [
    ({"wrench_offset": (0.0, 0.0, -30.0, 0.0, 0.0, 0.0)}, "wrench_hold"),  # beyond the 25 N hold level
    ({"rdt_silence": True}, "ft_timeout"),
], ids=["wrench", "ft_silence"])
def test_a_fault_between_steps_is_latched_and_ends_the_next_step(twin: TwinProcess, fresh: gym.Env, fault: dict,
                                                                 expected: str) -> None:
    egm = fresh.unwrapped.egm
    assert not fresh.step(np.zeros(6))[2]
    twin.faults.update(**fault)  # while the agent thinks
    time.sleep(0.3)
    twin.reset_faults()
    time.sleep(0.1)  # gone again before the next step
    motion = egm.status().motion_id
    _, _, terminated, _, info = fresh.step(np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0]))
    assert terminated and info["fault"] == expected
    assert egm.status().motion_id == motion  # nothing more was sent


# ---------------------------------------------------------------------- 3: ATI status latched
@pytest.mark.parametrize("status", [1 << 3, STATUS_SATURATION], ids=["error_bit", "saturation"])
@pytest.mark.parametrize("when", ["between_steps", "during_a_step"])
def test_a_single_record_status_error_is_latched(twin: TwinProcess, fresh: gym.Env, status: int, when: str) -> None:
    assert not fresh.step(np.zeros(6))[2]
    if when == "between_steps":
        twin.faults.rdt_status_once = status  # one record in a thousand per second, then healthy again
        time.sleep(0.05)
        _, _, terminated, _, info = fresh.step(np.zeros(6))
    else:
        twin.faults.update(rdt_delay=0.02, rdt_status_once=status)  # the record arrives inside the next step
        _, _, terminated, _, info = fresh.step(np.zeros(6))
        if not terminated:
            _, _, terminated, _, info = fresh.step(np.zeros(6))
    assert terminated and info["fault"].startswith("ft_status:"), info["fault"]
    assert ("saturation" in info["fault"]) == (status == STATUS_SATURATION)


# ---------------------------------------------------------------------- 2: only the configured senders
def test_strangers_on_the_egm_and_rdt_ports_are_counted_and_dropped(twin: TwinProcess, fresh: gym.Env) -> None:
    env = fresh.unwrapped
    assert not fresh.step(np.zeros(6))[2]
    twin.faults.update(egm_foreign=True, rdt_foreign=True)  # each genuine datagram preceded by a stranger's
    for _ in range(4):
        obs, _, terminated, _, info = fresh.step(np.zeros(6))
        assert not terminated, info["fault"]
    true = twin.true_wrench()
    np.testing.assert_allclose(obs[7:10], true[:3], atol=0.2)  # not the stranger's 50 N
    np.testing.assert_allclose(obs[0:3], twin.robot_pose_task()[0], atol=1e-3)  # not its wrist 3 cm higher
    assert info["egm"]["foreign"] > 0 and info["netft"]["foreign"] > 0
    assert env.egm.status().received > 0
