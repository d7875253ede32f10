"""The RWS client against the twin's RWS server: RobotWare 6 (HTTP, Digest) and 7 (HTTPS, Basic)."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import pytest

from suction_gym.hardware.drivers.rws import RwsAuthError, RwsClient, RwsConfig, RwsError
from suction_gym.hardware.log import CallLog, read_calls
from suction_gym.hardware.twin import Twin, loopback_rig_config

SIGNAL = "Local/DRV_1/DO_VACUUM"


def _twin(version: int) -> Twin:
    rig = loopback_rig_config("twin", {"rws": {"version": version, "vacuum_signal": SIGNAL},
                                       "twin": {"motors_on": False, "vacuum_on": False}})
    return Twin(rig).start()


def _client(twin: Twin, tmp_path: Path | None = None, **overrides) -> RwsClient:
    settings = {"host": "127.0.0.1", "port": twin.rws_port, "version": twin.rws_version, "timeout": 1.0,
                "vacuum_signal": SIGNAL, "ca_file": twin.tls_cert, **overrides}
    return RwsClient(RwsConfig(**settings), CallLog(tmp_path / "rws.jsonl" if tmp_path else None))


@pytest.fixture(scope="module", params=[6, 7], ids=["RW6-http-digest", "RW7-https-basic"])
def twin(request):
    if request.param == 7 and shutil.which("openssl") is None:
        pytest.skip("openssl is needed to make the twin's TLS certificate")
    twin = _twin(request.param)
    yield twin
    twin.stop()


def test_controller_rapid_and_vacuum_round_trip(twin: Twin, tmp_path: Path) -> None:
    rws = _client(twin, tmp_path)
    try:
        twin.set_motors(False)
        twin.robot.rapid_running = False
        assert rws.controller_state() == "motoroff"
        assert rws.operation_mode() == "AUTO"
        with pytest.raises(RwsError, match="HTTP 400"):
            rws.start_rapid()  # motors off: the controller refuses
        rws.set_motors(True)
        assert rws.controller_state() == "motoron"
        assert rws.rapid_state() == "stopped"
        rws.start_rapid()
        assert rws.rapid_state() == "running" and twin.robot.rapid_running
        rws.set_vacuum(True)  # written, then read back
        assert rws.vacuum() and twin.vacuum_on
        rws.write_signal(SIGNAL, 0)
        assert not rws.vacuum()
        rws.stop_rapid()
        assert rws.rapid_state() == "stopped"
        with pytest.raises(RwsError, match="404"):
            rws.read_signal("Local/DRV_1/NO_SUCH_SIGNAL")
    finally:
        rws.close()
    calls = read_calls(tmp_path / "rws.jsonl")
    assert len(calls) == rws.calls
    assert {c["method"] for c in calls} == {"GET", "POST"}
    assert all("elapsed" in c for c in calls)
    assert not any("robotics" in str(c) for c in calls)  # no credentials in the log


def test_session_cookie_spares_repeated_authentication(twin: Twin) -> None:
    rws = _client(twin)
    try:
        before = len(twin.rws.sessions)
        for _ in range(5):
            rws.controller_state()
        assert len(twin.rws.sessions) - before <= 1  # one session for all calls
    finally:
        rws.close()


def test_wrong_password_and_injected_auth_failure_raise_auth_error(twin: Twin) -> None:
    with pytest.raises(RwsAuthError, match="401"):
        _client(twin, password="wrong").controller_state()
    twin.faults.rws_auth_failure = True
    try:
        with pytest.raises(RwsAuthError):
            _client(twin).controller_state()
    finally:
        twin.faults.rws_auth_failure = False


def test_every_call_has_a_timeout(twin: Twin) -> None:
    twin.faults.rws_delay = 1.0
    try:
        start = time.monotonic()
        with pytest.raises(RwsError):
            _client(twin, timeout=0.2).controller_state()
        assert time.monotonic() - start < 0.9
    finally:
        twin.faults.rws_delay = 0.0


def test_unreachable_controller_fails_fast() -> None:
    rws = RwsClient(RwsConfig(host="127.0.0.1", port=1, version=6, timeout=0.5))
    with pytest.raises(RwsError):
        rws.controller_state()
