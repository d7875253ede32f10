"""suction_gym/BlockTiltReal-v0 through its real drivers against the loopback twin: API, safety, shutdown, logs."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import pytest

import suction_gym  # noqa: F401  (registers the simulated env)
from suction_gym.hardware.drivers.netft import CMD_SET_SOFTWARE_BIAS, STATUS_SATURATION
from suction_gym.hardware.twin import TwinProcess

# Real-time loopback runs against the twin: deselected by default (pyproject, docs/safety.md).
pytestmark = [pytest.mark.realtime, pytest.mark.usefixtures("realtime_scheduling", "frozen_collector")]

START_Z = 0.1107  # the light task's nominal wrist height
# the twin runs in its own process; the env here still meets a shared machine's pauses (a GC pass, the load):
# watchdogs a little longer than a real rig's, and objects made so far frozen out of the collector
WATCHDOGS = {"egm_timeout": 0.15, "ft_timeout": 0.15}
SHARED_TWIN_RIG = {
    "safety": {"workspace_max": [0.20, 0.08, START_Z + 0.015], "tilt_cone_deg": 3.0, "max_step_translation": 0.006,
               "max_cycle_translation": 0.0005, **WATCHDOGS},  # a slow per-cycle limit, to see it act
    "episode": {"approach_speed": 0.05, "bias_on_reset": False, "settle_time": 0.1, "sigint_handler": False},
    "wrench": {"bias_mode": "box"},
}


def settled_position(twin: TwinProcess, timeout: float = 0.5) -> np.ndarray:
    """The wrist's position once it has stopped: two reads 20 ms apart agree (a loaded machine may lag a cycle more)."""
    deadline = time.monotonic() + timeout
    position = twin.robot_pose_task()[0]
    while True:
        time.sleep(0.02)
        again = twin.robot_pose_task()[0]
        if np.abs(again - position).max() <= 1e-9 or time.monotonic() > deadline:
            return again
        position = again


# ---------------------------------------------------------------------- API
def test_spaces_and_task_equal_the_simulations(make_real_env, twin: TwinProcess) -> None:
    for kwargs in ({}, {"task": "heavy", "finger_offset": 0.005, "target_angle_deg": 45.0}):
        sim = gym.make("suction_gym/BlockTilt-v0", **kwargs)
        real = make_real_env(twin, **kwargs)
        try:
            assert real.observation_space == sim.observation_space
            assert real.action_space == sim.action_space
            a, b = real.unwrapped.task, sim.unwrapped.task
            for name in ("name", "block_mass", "finger_offset", "target_angle", "max_episode_steps", "control_period"):
                assert getattr(a, name) == getattr(b, name), name
            for name in ("block_size", "reference_angles", "initial_wrist_position", "initial_wrist_quat",
                         "action_scale", "edge_points_object"):
                np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        finally:
            real.close()
            sim.close()


def test_reset_observes_what_the_twin_simulates(twin: TwinProcess, fresh: gym.Env) -> None:
    obs, info = fresh.reset(options={"bias": True})
    assert fresh.observation_space.contains(obs) and info["fault"] is None and twin.sealed
    position, quat = twin.robot_pose_task()
    np.testing.assert_allclose(obs[0:3], position, atol=1e-6)
    np.testing.assert_allclose(obs[3:7], quat, atol=1e-6)
    np.testing.assert_allclose(obs[3:7], [0, 1, 0, 0], atol=1e-6)
    obs, _, terminated, _, info = fresh.step(np.array([0.0, 0.0, -0.2, 0.0, 0.0, 0.0]))  # press 1 mm
    assert not terminated
    time.sleep(0.05)
    obs = fresh.unwrapped._observe()
    true = twin.true_wrench()
    assert true[2] < -1.0  # pressing: the cup pushes the tool back (Fz < 0, tool z into the block)
    np.testing.assert_allclose(obs[7:10], true[:3], atol=0.05 + 0.02 * np.abs(true[:3]).max())
    # the box's software bias is one record (the twin's torque noise: 1.5 N mm per axis) and the reading a mean
    # of 10: their difference has a 1.6 N mm spread per axis, so 5 N mm is a bound at about 3 sigma
    np.testing.assert_allclose(obs[10:13], true[3:], atol=0.005)
    assert info["object_angle"] != info["object_angle"]  # no estimator: NaN


# ---------------------------------------------------------------------- commands refused or limited
def test_nan_and_inf_actions_are_refused_before_anything_is_sent(twin: TwinProcess, fresh: gym.Env) -> None:
    egm = fresh.unwrapped.egm
    motion = egm.status().motion_id
    since = time.monotonic()  # the set-points the twin received from now on (its log is a bounded deque)
    for bad in ([np.nan, 0, 0, 0, 0, 0], [0, 0, 0, np.inf, 0, 0], [0, 0, 0, 0, 0, -np.inf]):
        with pytest.raises(ValueError, match="finite"):
            fresh.step(np.array(bad))
    with pytest.raises(ValueError, match="shape"):
        fresh.step(np.zeros(5))
    time.sleep(0.03)
    assert egm.status().motion_id == motion
    assert len({tuple(p.round(9)) for t, p, _ in list(twin.egm.sensor_poses) if t >= since}) <= 1  # it stayed
    assert not fresh.step(np.zeros(6))[2]  # the env goes on


def test_step_and_cycle_motion_limits(twin: TwinProcess, fresh: gym.Env) -> None:
    before = fresh.unwrapped._cmd_p.copy()
    since = time.monotonic()
    _, _, terminated, _, info = fresh.step(np.array([1.0, -1.0, 0.0, 0.0, 0.0, 0.0]))  # 7.1 mm > 6 mm per step
    assert not terminated and info["step_clamped"]
    assert np.linalg.norm(info["commanded_position"] - before) == pytest.approx(0.006, abs=1e-9)
    assert fresh.unwrapped.egm.status().rate_limited > 0
    # the robot gets there (rate-limited at 0.5 mm per 4 ms cycle: allow a loaded machine a moment), and only then
    # are all the set-points of the motion in the twin's log: read at once, a starved twin may not have them yet
    deadline = time.monotonic() + 1.0
    position, _ = twin.robot_pose_task()
    while np.abs(position - info["commanded_position"]).max() > 5e-4 and time.monotonic() < deadline:
        time.sleep(0.01)
        position, _ = twin.robot_pose_task()
    np.testing.assert_allclose(position, info["commanded_position"], atol=5e-4)
    time.sleep(0.05)  # the set-points of the motion's last cycles, and a few of the hold after it
    log = list(twin.egm.sensor_poses)
    first = next((i for i, (t, _, _) in enumerate(log) if t >= since), len(log))
    streamed = np.array([p for _, p, _ in log[max(first - 1, 0):]]).reshape(-1, 3)  # from the hold before the step
    span = np.linalg.norm(streamed[-1] - streamed[0]) if len(streamed) else 0.0
    assert span == pytest.approx(0.006, abs=1e-5), f"the twin's log covers {span * 1e3:.3f} mm of the 6 mm motion"
    cycle = np.linalg.norm(np.diff(streamed, axis=0), axis=1)
    assert cycle.max() <= fresh.unwrapped.safety.max_cycle_translation + 1e-9  # 0.5 mm per 4 ms


def test_workspace_box_refuses_a_commanded_pose(twin: TwinProcess, fresh: gym.Env) -> None:
    up = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])  # 5 mm up per step; the box ends 15 mm above the start
    for _ in range(3):
        _, _, terminated, _, info = fresh.step(up)
        assert not terminated, info["fault"]
    held = settled_position(twin)
    _, reward, terminated, _, info = fresh.step(up)
    assert terminated and info["fault"].startswith("workspace:") and "box" in info["fault"]
    assert info["reward_terms"]["failure"] < 0
    np.testing.assert_allclose(twin.robot_pose_task()[0], held, atol=2e-4)  # nothing was sent
    with pytest.raises(RuntimeError, match="reset"):
        fresh.step(np.zeros(6))
    obs, info = fresh.reset()  # from the box's edge (the set-point read back on it): the way back is allowed
    assert info["fault"] is None
    np.testing.assert_allclose(obs[0:3], fresh.unwrapped.task.initial_wrist_position, atol=1e-3)


def test_tilt_cone_refuses_a_commanded_pose(twin: TwinProcess, fresh: gym.Env) -> None:
    motion = fresh.unwrapped.egm.status().motion_id
    _, _, terminated, _, info = fresh.step(np.array([0.0, 0.0, 0.0, 0.0, 1.0, 0.0]))  # 5.7 deg > the 3 deg cone
    assert terminated and "cone" in info["fault"]
    assert fresh.unwrapped.egm.status().motion_id == motion


def test_measured_pose_outside_the_box_is_a_fault_and_the_robot_holds(twin: TwinProcess, fresh: gym.Env) -> None:
    twin.faults.feedback_offset = (0.0, 0.0, 0.03)  # the controller reports the wrist 3 cm higher
    for _ in range(5):  # the 3 cm jump is first taken for a corrupted datagram, until the robot could have moved so
        _, _, terminated, _, info = fresh.step(np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0]))
        if terminated:
            break
    assert terminated and info["fault"] == "egm:measured_pose_unsafe"
    held = settled_position(twin)  # the robot reaches the held set-point (it lags a cycle)
    time.sleep(0.1)
    np.testing.assert_allclose(twin.robot_pose_task()[0], held, atol=1e-9)


# ---------------------------------------------------------------------- watchdogs and device states
@pytest.mark.parametrize(("fault", "expected"), [
    ({"egm_silence": True}, "egm_timeout"),
    ({"rdt_silence": True}, "ft_timeout"),
    ({"rdt_status": STATUS_SATURATION}, "ft_status:"),
])
def test_watchdogs_and_status_word_end_the_episode_and_the_robot_holds(twin: TwinProcess, fresh: gym.Env, fault: dict,
                                                                      expected: str) -> None:
    fresh.step(np.zeros(6))
    twin.faults.update(**fault)
    start = time.monotonic()
    for _ in range(10):
        _, _, terminated, _, info = fresh.step(np.array([0.6, 0.0, 0.0, 0.0, 0.0, 0.0]))
        if terminated:
            break
    assert terminated and info["fault"].startswith(expected), info["fault"]
    assert time.monotonic() - start < fresh.unwrapped.safety.ft_timeout + 0.15
    if "rdt_status" in fault:
        assert "saturation" in info["fault"]
    held = settled_position(twin)
    time.sleep(0.1)
    np.testing.assert_allclose(twin.robot_pose_task()[0], held, atol=1e-9)


def test_no_motion_while_motors_are_off(twin: TwinProcess, fresh: gym.Env) -> None:
    twin.set_motors(False)
    time.sleep(0.02)
    before = twin.robot_pose_task()[0]
    motion = fresh.unwrapped.egm.status().motion_id
    _, _, terminated, _, info = fresh.step(np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    assert terminated and info["fault"] == "motors_off"
    assert fresh.unwrapped.egm.status().motion_id == motion
    np.testing.assert_allclose(twin.robot_pose_task()[0], before, atol=1e-9)
    twin.set_motors(True)
    fresh.reset()  # comes back once the motors are on


@pytest.mark.parametrize("level", ["hold", "retreat"])
def test_wrench_limits_hold_or_retreat_then_end_the_episode(twin: TwinProcess, fresh: gym.Env, level: str) -> None:
    fresh.step(np.zeros(6))
    force = -30.0 if level == "hold" else -45.0  # beyond 25 N (hold) or 40 N (retreat)
    before = twin.robot_pose_task()[0]
    twin.faults.wrench_offset = (0.0, 0.0, force, 0.0, 0.0, 0.0)
    _, reward, terminated, _, info = fresh.step(np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0]))
    assert terminated and info["fault"] == f"wrench_{level}"
    assert info["reward_terms"]["force"] < 0
    time.sleep(0.1 if level == "hold" else 0.7)
    after = twin.robot_pose_task()[0]
    if level == "hold":
        assert after[2] == pytest.approx(before[2], abs=2e-4)
    else:  # backed off 1 cm along the tool's -z (up) with the vacuum released
        assert after[2] - before[2] == pytest.approx(0.01, abs=1e-3)
        assert not twin.vacuum_on


def test_bias_only_when_commanded(twin: TwinProcess, fresh: gym.Env) -> None:
    pipeline = fresh.unwrapped.pipeline
    biases = twin.box.commands.count(CMD_SET_SOFTWARE_BIAS)
    bias = pipeline.bias.copy()
    fresh.step(np.zeros(6))
    fresh.reset()
    fresh.reset(options={"bias": False})
    assert twin.box.commands.count(CMD_SET_SOFTWARE_BIAS) == biases
    np.testing.assert_array_equal(pipeline.bias, bias)
    fresh.reset(options={"bias": True})
    assert twin.box.commands.count(CMD_SET_SOFTWARE_BIAS) == biases + 1
    with pytest.raises(ValueError, match="unknown"):
        fresh.reset(options={"bais": True})


def test_lossy_reordering_network_with_garbage_is_counted_and_survived(twin: TwinProcess, fresh: gym.Env) -> None:
    twin.faults.update(egm_loss=0.05, egm_reorder=0.05, egm_garbage=0.03, rdt_loss=0.05, rdt_reorder=0.05,
                       rdt_garbage=0.03)
    for _ in range(12):
        _, _, terminated, _, info = fresh.step(np.zeros(6))
        assert not terminated, info["fault"]
    egm, netft = info["egm"], info["netft"]
    assert egm["missed"] > 0 and egm["late"] > 0 and egm["malformed"] > 0
    assert netft["gaps"] > 0 and netft["late"] > 0 and netft["malformed"] > 0
