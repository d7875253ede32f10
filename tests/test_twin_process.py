"""TwinProcess: the twin in its own process mirrors the in-process twin's interface."""

from __future__ import annotations

import os

import numpy as np
import pytest

from suction_gym.hardware.config import RealRigConfig
from suction_gym.hardware.twin import TwinProcess, loopback_rig_config


@pytest.fixture(scope="module")
def remote():
    twin = TwinProcess(loopback_rig_config("twin")).start()
    yield twin
    twin.stop()


def test_it_runs_in_another_process_and_serves_its_ports(remote: TwinProcess) -> None:
    assert remote.alive and remote.pid != os.getpid()
    overrides = remote.rig_overrides()
    assert overrides["netft"]["rdt_port"] > 0 and overrides["rws"]["port"] > 0
    assert isinstance(remote.rig, RealRigConfig)  # frozen configs come back by value


def test_reads_writes_and_calls_reach_the_twins_objects(remote: TwinProcess) -> None:
    assert remote.faults.egm_silence is False
    remote.faults.egm_silence = True  # an attribute of a remote object, written there
    assert remote.faults.current.egm_silence is True
    remote.reset_faults()
    assert remote.faults.egm_silence is False
    remote.faults.update(wrench_offset=(0.0, 0.0, 1.5, 0.0, 0.0, 0.0))
    assert remote.faults.wrench_offset == (0.0, 0.0, 1.5, 0.0, 0.0, 0.0)
    remote.reset_faults()
    position, quat = remote.robot_pose_task()
    np.testing.assert_allclose(quat, [0.0, 1.0, 0.0, 0.0], atol=1e-9)
    assert position.shape == (3,)
    assert "in process" in repr(remote.robot)  # a handle on the twin's robot, not a copy


def test_errors_in_the_twin_are_raised_here(remote: TwinProcess) -> None:
    with pytest.raises(AttributeError, match="no_such_thing"):
        _ = remote.no_such_thing
    with pytest.raises(KeyError, match="no_such_fault"):
        remote.faults.update(no_such_fault=1.0)


def test_stop_ends_the_process_and_further_use_is_an_error() -> None:
    twin = TwinProcess(loopback_rig_config("twin")).start()
    twin.stop()
    twin.stop()  # idempotent
    assert not twin.alive
    with pytest.raises(RuntimeError, match="not running"):
        twin.stats()
