"""A safe first contact: the template refuses until filled in, dry run stays on, connection errors say where.

Only the loopback range is ever addressed: the template is loaded and checked, never run;
the envs here point at 127.0.0.1 ports that are free or held by this test.
"""

from __future__ import annotations

import socket
from pathlib import Path

import gymnasium as gym
import pytest

import suction_gym  # noqa: F401  (registers the environments)
from suction_gym.config import ConfigError
from suction_gym.hardware import REAL_ENV_ID
from suction_gym.hardware.config import load_rig_config
from suction_gym.hardware.first_contact import (
    ADDRESS_KEYS,
    RigUnreachableError,
    check_rig_addresses,
    explained_connection_errors,
    is_placeholder,
    placeholder_keys,
)
from suction_gym.hardware.twin import TwinProcess, loopback_rig_config

TEMPLATE = Path(__file__).resolve().parent.parent / "configs" / "real" / "irb120.yaml"
QUICK = {"episode": {"sigint_handler": False, "egm_start_timeout": 1.0}, "netft": {"start_timeout": 0.5}}
LOOPBACK_ADDRESSES = {"egm": {"host": "127.0.0.1", "controller_host": "127.0.0.1"},
                      "netft": {"host": "127.0.0.1", "local_host": "127.0.0.1"}, "rws": {"host": "127.0.0.1"}}


def _free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def test_the_template_names_every_address_to_fill_in_and_stays_in_dry_run() -> None:
    template = load_rig_config(TEMPLATE)
    keys = [f"{section}.{name}" for section, name in ADDRESS_KEYS]
    assert placeholder_keys(template) == keys
    with pytest.raises(ConfigError, match="nothing was connected") as refused:
        check_rig_addresses(template)
    assert all(key in str(refused.value) for key in keys)
    filled = load_rig_config(TEMPLATE, LOOPBACK_ADDRESSES)
    assert placeholder_keys(filled) == [] and filled.dry_run, "a filled-in template starts in dry run"
    check_rig_addresses(filled)
    partly = load_rig_config(TEMPLATE, {"rws": {"host": "127.0.0.1"}})
    assert "rws.host" not in placeholder_keys(partly) and "netft.host" in placeholder_keys(partly)
    assert all(is_placeholder(v) for v in ("", "  ", "<the controller>", "FILL-IN", "change_me", None))
    assert not any(is_placeholder(v) for v in ("127.0.0.1", "192.168.125.1", "robot.lab.local", "::1"))


def test_the_env_refuses_placeholders_before_any_socket_opens() -> None:
    rig = loopback_rig_config("twin", {**QUICK, "egm": {"controller_host": "<the controller's address>"}})
    with pytest.raises(ConfigError, match="egm.controller_host") as refused:
        gym.make(REAL_ENV_ID, config=rig)
    assert "rws.host" not in str(refused.value)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", rig.egm.port))  # the EGM port was never bound


def test_nothing_listening_names_the_host_port_and_the_twin() -> None:
    port = _free_tcp_port()
    rig = loopback_rig_config("twin", {**QUICK, "rws": {"host": "127.0.0.1", "port": port}})
    env = gym.make(REAL_ENV_ID, config=rig)
    try:
        with pytest.raises(RigUnreachableError) as failed, explained_connection_errors(rig):
            env.reset(seed=0)
    finally:
        env.close()
    message = str(failed.value)
    assert f"RWS at 127.0.0.1:{port} (rws.host, rws.port)" in message
    assert "scripts/twin.py --config twin" in message and "is the address right" in message


def test_a_busy_port_is_named_with_what_holds_it() -> None:
    rig = loopback_rig_config("twin", QUICK)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("127.0.0.1", rig.egm.port))
        with pytest.raises(RigUnreachableError) as failed, explained_connection_errors(rig):
            gym.make(REAL_ENV_ID, config=rig)
    message = str(failed.value)
    assert f"EGM port on this PC at 127.0.0.1:{rig.egm.port}" in message and "port is busy" in message


def test_a_dry_run_switches_nothing_on_the_twin() -> None:
    """Dry run on a controller with its motors off: refused, and motors, RAPID and the vacuum are left as they were."""
    rig = loopback_rig_config("twin", {**QUICK, "dry_run": True,
                                       "twin": {"motors_on": False, "rapid_running": False, "vacuum_on": False}})
    twin = TwinProcess(rig).start()
    try:
        position = twin.robot_pose_task()[0].copy()
        env = gym.make(REAL_ENV_ID, config=twin.rig, overrides=twin.rig_overrides())
        try:
            with pytest.raises(RuntimeError, match="motoroff"):
                env.reset(seed=0)
        finally:
            env.close()
        assert not twin.robot.motors_on and not twin.robot.rapid_running and not twin.vacuum_on
        assert (twin.robot_pose_task()[0] == position).all()
    finally:
        twin.stop()
