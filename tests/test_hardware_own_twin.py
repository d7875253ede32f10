"""The real env against a loopback twin of its own per test: shutdown, Ctrl-C, exceptions, dry run, logs, auth.

Each test here starts its own twin (in its own process), so none runs beside the shared twin and env of
``test_hardware_env.py``: two rigs streaming at once would double the real-time load on a 2-core machine.
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import suction_gym  # noqa: F401  (registers the simulated env)
from suction_gym.hardware import REAL_ENV_ID
from suction_gym.hardware.drivers.egm import decode_robot, decode_sensor
from suction_gym.hardware.drivers.netft import CMD_STOP, parse_records
from suction_gym.hardware.drivers.rws import RwsAuthError
from suction_gym.hardware.log import EGM, RDT, RX, TX, read_calls, read_datagrams
from suction_gym.hardware.real.env import HardwareError
from suction_gym.hardware.twin import TwinProcess, loopback_rig_config

# Real-time loopback runs against the twin: deselected by default (pyproject, docs/safety.md).
pytestmark = [pytest.mark.realtime, pytest.mark.usefixtures("realtime_scheduling", "frozen_collector")]

REPO = Path(__file__).resolve().parents[1]
START_Z = 0.1107  # the light task's nominal wrist height
# the twin runs in its own process; the env here still meets a shared machine's pauses (a GC pass, the load):
# watchdogs a little longer than a real rig's, and objects made so far frozen out of the collector
WATCHDOGS = {"egm_timeout": 0.15, "ft_timeout": 0.15}
SLOW_RIG_BASE = {
    "safety": {"workspace_max": [0.20, 0.08, START_Z + 0.015], **WATCHDOGS},
    "episode": {"approach_speed": 0.05, "settle_time": 0.1, "sigint_handler": False},
}
FAST_RIG = {"safety": WATCHDOGS, "episode": {"approach_speed": 0.05, "settle_time": 0.1, "sigint_handler": False}}




@pytest.fixture()
def own_twin():
    twin = TwinProcess(loopback_rig_config("twin", FAST_RIG)).start()
    yield twin
    twin.stop()


def _until(predicate, timeout: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())


def _assert_shut_down(twin: TwinProcess) -> None:
    """RDT stopped, RAPID stopped, vacuum off (twin.yaml's vacuum_on_close), EGM silent."""
    assert _until(lambda: twin.box.commands and twin.box.commands[-1] == CMD_STOP)
    assert not twin.box.streaming and not twin.robot.rapid_running and not twin.vacuum_on
    replies = twin.egm.replies
    time.sleep(0.1)
    assert twin.egm.replies == replies


# ---------------------------------------------------------------------- shutdown, dry run, logs
def test_close_shuts_down_cleanly_and_logs_everything_for_replay(make_real_env, own_twin: TwinProcess,
                                                                  tmp_path: Path) -> None:
    env = make_real_env(own_twin, log_dir=tmp_path)
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.array([0.2, 0.0, -0.2, 0.0, 0.0, 0.0]))
    folder = env.unwrapped.log_folder
    env.close()
    env.close()  # idempotent
    _assert_shut_down(own_twin)
    with pytest.raises(RuntimeError, match="shut down"):
        env.reset()
    egm = list(read_datagrams(folder / "egm.bin"))
    assert sum(d.direction == TX for d in egm) > 100
    for d in egm:
        assert d.channel == EGM
        (decode_sensor if d.direction == TX else decode_robot)(d.payload)
    rdt = list(read_datagrams(folder / "rdt.bin"))
    assert sum(len(parse_records(d.payload)) for d in rdt if d.direction == RX) > 300
    assert any(d.direction == TX for d in rdt) and all(d.channel == RDT for d in rdt)
    calls = read_calls(folder / "rws.jsonl")
    assert any(c.get("path", "").startswith("/rw/iosystem/signals") for c in calls)
    assert calls[-1] == {**calls[-1], "event": "shutdown", "reason": "close"}


def test_an_exception_inside_step_shuts_down_cleanly(make_real_env, own_twin: TwinProcess) -> None:
    calls = []

    def broken_estimator(obs: np.ndarray) -> float:
        calls.append(obs)
        if len(calls) > 2:
            raise ZeroDivisionError("estimator bug")
        return 0.0

    env = make_real_env(own_twin, angle_estimator=broken_estimator)
    env.reset(seed=0)
    env.step(np.zeros(6))
    with pytest.raises(ZeroDivisionError):
        env.step(np.zeros(6))
    _assert_shut_down(own_twin)
    assert "ZeroDivisionError" in env.unwrapped.shutdown_reason
    with pytest.raises(RuntimeError, match="shut down"):
        env.step(np.zeros(6))
    env.close()


def test_a_reset_that_ends_on_a_wrench_names_the_wrench_and_its_levels(own_twin: TwinProcess) -> None:
    own_twin.faults.wrench_offset = (0.0, 0.0, -45.0, 0.0, 0.0, 0.0)  # beyond the 40 N retreat level, never biased
    overrides = {**own_twin.rig_overrides(), "episode": {"bias_on_reset": False}}
    env = gym.make(REAL_ENV_ID, config=own_twin.rig, overrides=overrides)
    try:
        with pytest.raises(HardwareError, match=r"reset failed: wrench_retreat: \|F\| 4[4-6]\.\d N, .*retreat 40 N"):
            env.reset(seed=0)
    finally:
        env.close()

def _normal_scheduling() -> None:
    """A script under test starts at normal scheduling, as a user's would (this process may be real-time)."""
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def test_sigint_shuts_down_cleanly(own_twin: TwinProcess) -> None:
    script = textwrap.dedent("""
        import json, sys, time
        import gymnasium as gym
        import numpy as np
        import suction_gym  # noqa: F401  (registers the env)
        rig, overrides = json.loads(sys.argv[1]), json.loads(sys.argv[2])
        rig["episode"]["sigint_handler"] = True
        env = gym.make("suction_gym/BlockTiltReal-v0", config=rig, overrides=overrides)
        env.reset(seed=0)
        print("READY", flush=True)
        while True:
            env.step(np.zeros(6))
    """)
    from suction_gym.hardware.config import rig_to_dict

    rig = rig_to_dict(own_twin.rig)
    process = subprocess.Popen([sys.executable, "-c", script, json.dumps(rig), json.dumps(own_twin.rig_overrides())],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
                               env={**os.environ, "PYTHONPATH": str(REPO)}, preexec_fn=_normal_scheduling)
    try:
        line = ""
        deadline = time.monotonic() + 40
        while "READY" not in line and time.monotonic() < deadline and process.poll() is None:
            ready, _, _ = select.select([process.stdout], [], [], max(0.0, deadline - time.monotonic()))
            if ready:
                line = process.stdout.readline()
        assert "READY" in line, process.stderr.read() if process.poll() is not None else "no READY"
        time.sleep(0.2)
        assert own_twin.box.streaming and own_twin.robot.rapid_running
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=20)
    finally:
        if process.poll() is None:
            process.kill()
    assert "KeyboardInterrupt" in stderr
    _assert_shut_down(own_twin)


def test_dry_run_observes_but_never_moves_or_switches(own_twin: TwinProcess) -> None:
    own_twin.set_motors(True)
    own_twin.robot.rapid_running = True  # the operator started the EGM program by hand
    # the template's operator prompt, and no terminal (pytest's stdin): a dry run places nothing, asks nothing
    overrides = {**own_twin.rig_overrides(), "episode": {"reset_url": None, "operator_prompt": True}}
    env = gym.make(REAL_ENV_ID, config=own_twin.rig, overrides=overrides, dry_run=True)
    try:
        since = time.monotonic()
        obs, info = env.reset(seed=0)
        start = own_twin.robot_pose_task()[0]
        for _ in range(5):
            obs, _, terminated, _, info = env.step(np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
            assert not terminated, info["fault"]
        assert info["dry_run"] and info["commanded_position"][0] - start[0] == pytest.approx(0.025, abs=1e-6)
        np.testing.assert_allclose(own_twin.robot_pose_task()[0], start, atol=1e-9)
        np.testing.assert_allclose(obs[0:3], start, atol=1e-6)
        # what it sends (docs/safety.md): every answer is the pose the robot stood at when the stream began
        answers = np.array([p for t, p, _ in list(own_twin.egm.sensor_poses) if t >= since])
        assert len(answers) > 10 and np.ptp(answers, axis=0).max() < 1e-9
    finally:
        env.close()
    assert all(method == "GET" for method, _ in own_twin.rws.calls)  # no motors, RAPID or vacuum writes
    assert own_twin.vacuum_on and own_twin.robot.rapid_running


def test_an_operator_prompt_without_a_terminal_is_an_error_not_a_hang(own_twin: TwinProcess) -> None:
    overrides = {**own_twin.rig_overrides(), "episode": {"reset_url": None, "operator_prompt": True}}
    env = gym.make(REAL_ENV_ID, config=own_twin.rig, overrides=overrides)
    try:
        with pytest.raises(HardwareError, match="operator_prompt"):
            env.reset(seed=0)  # pytest's stdin is no terminal: it says so instead of blocking on input()
    finally:
        env.close()


def test_authentication_failure_stops_the_reset_cleanly(make_real_env, own_twin: TwinProcess) -> None:
    own_twin.faults.rws_auth_failure = True
    env = make_real_env(own_twin)
    with pytest.raises(RwsAuthError):
        env.reset(seed=0)
    with pytest.raises(RuntimeError, match="shut down"):
        env.reset(seed=0)
    env.close()


def test_robotware7_rig_runs_over_https_with_basic_auth(make_real_env) -> None:
    rig = loopback_rig_config("twin", {**FAST_RIG, "rws": {"version": 7, "vacuum_signal": "EtherCAT/DSQC1030/DO_VAC"}})
    twin = TwinProcess(rig).start()
    try:
        env = make_real_env(twin)
        try:
            env.reset(seed=0)
            for _ in range(2):
                assert not env.step(np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0]))[2]
        finally:
            env.close()
        paths = {path.split("?")[0] for _, path in twin.rws.calls}
        assert {"/rw/panel/ctrl-state", "/rw/rapid/execution/start", "/rw/rapid/execution/stop",
                "/rw/iosystem/signals/EtherCAT/DSQC1030/DO_VAC/set-value"} <= paths
        _assert_shut_down(twin)
    finally:
        twin.stop()


# ---------------------------------------------------------------------- a motion outlasting its step
@pytest.fixture()
def slow_rig(make_real_env):
    """A twin and env whose per-cycle limit makes a full step's motion outlast the step (5 mm at 5 mm/s)."""
    safety = {**SLOW_RIG_BASE["safety"], "max_cycle_translation": 0.00002, "command_timeout": 0.2}
    rig = loopback_rig_config("twin", {**SLOW_RIG_BASE, "safety": safety})
    twin = TwinProcess(rig).start()
    env = make_real_env(twin)
    yield twin, env
    env.close()
    twin.stop()


def test_a_silent_main_thread_holds_a_motion_still_under_way(slow_rig) -> None:
    twin, env = slow_rig
    env.reset(seed=0)
    start = twin.robot_pose_task()[0]
    _, _, terminated, _, info = env.step(np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]))  # 5 mm, about 1 s of motion
    assert not terminated, info["fault"]
    time.sleep(1.5)  # the agent (or a hung main thread) says nothing for longer than command_timeout
    moved = twin.robot_pose_task()[0][0] - start[0]
    assert moved < 0.004, f"the robot went on for {moved * 1e3:.2f} mm"  # held well before the 5 mm
    _, _, terminated, _, info = env.step(np.zeros(6))
    assert terminated and info["fault"] == "command_timeout"
