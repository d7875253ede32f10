"""The twin's RWS server: RobotWare 6 (HTTP, Digest) or 7 (HTTPS, Basic) on the robot's controller state.

It answers what the real env calls (controller state and motors, operating mode,
RAPID execution start and stop, digital signals read and written) in the spelling of
the configured generation, with its authentication and session cookies, and the
``rws_auth_failure`` / ``rws_delay`` faults. Paths under ``/twin/`` go to the twin's
own control endpoints without authentication.
"""

from __future__ import annotations

import base64
import contextlib
import secrets
import threading
import time
from collections.abc import Callable
from typing import Any

from suction_gym.hardware.drivers.rws import (
    DIGEST_REALM,
    RW6_DEFAULT_USER,
    RW7_DEFAULT_USER,
    RwsConfig,
    digest_response,
    parse_challenge,
)
from suction_gym.hardware.twin.faults import TwinFaults
from suction_gym.hardware.twin.http import HttpRequest, HttpResponse
from suction_gym.hardware.twin.robot import TwinRobot, signal_key

TwinEndpoints = Callable[[HttpRequest], HttpResponse]


class RwsServer:
    """The controller's web services (see the module docstring); an :class:`~.http.HttpResource`.

    Args:
        robot: the controller state it reads and switches.
        faults: the twin's live faults (``rws_*``).
        config: the rig's RWS settings (generation, credentials).
        twin_endpoints: what answers ``/twin/...``.
    """

    def __init__(self, robot: TwinRobot, faults: TwinFaults, config: RwsConfig, twin_endpoints: TwinEndpoints) -> None:
        self.robot, self.faults = robot, faults
        self.version = config.version
        default = RW6_DEFAULT_USER if config.version == 6 else RW7_DEFAULT_USER
        self.credentials = (config.username or default[0], config.password or default[1])
        self.twin_endpoints = twin_endpoints
        self.sessions: set[str] = set()
        self._nonces: set[str] = set()
        self._lock = threading.Lock()
        self.calls: list[tuple[str, str]] = []

    # ------------------------------------------------------------------ HTTP
    def answer(self, request: HttpRequest) -> HttpResponse:
        if request.path.startswith("/twin/"):
            return self.twin_endpoints(request)
        faults = self.faults.current
        if faults.rws_delay > 0:
            time.sleep(faults.rws_delay)
        ok, headers = self._check_auth(request)
        self.calls.append((request.method, request.target or request.path))
        if not ok:
            return HttpResponse(401, b"<html><body>401 Unauthorized</body></html>", "text/html", headers)
        status, body = self.handle(request.method, request.path, request.query, request.form)
        content_type = "application/json" if self.version == 6 else "application/hal+json;v=2.0"
        return HttpResponse.json(status, body, content_type, headers)

    def _check_auth(self, request: HttpRequest) -> tuple[bool, dict[str, str]]:
        """Whether the request is authenticated; headers to add (a session cookie or a challenge)."""
        if self.faults.rws_auth_failure:
            return False, self._challenge()
        for part in request.headers.get("Cookie", "").split(";"):
            name, _, value = part.strip().partition("=")
            if name == "-http-session-" and value in self.sessions:
                return True, {}
        auth = request.headers.get("Authorization", "")
        user, password = self.credentials
        ok = False
        if self.version == 7 and auth.startswith("Basic "):
            with contextlib.suppress(ValueError):
                ok = base64.b64decode(auth[6:]).decode() == f"{user}:{password}"
        elif self.version == 6 and auth.startswith("Digest "):
            params = parse_challenge(auth)
            if params.get("nonce") in self._nonces and params.get("username") == user:
                expected = digest_response(user, password, request.method, params.get("uri", ""),
                                           {"realm": DIGEST_REALM, "nonce": params["nonce"], "qop": "auth"},
                                           int(params.get("nc", "1"), 16), params.get("cnonce", ""))
                ok = parse_challenge(expected).get("response") == params.get("response")
        if not ok:
            return False, self._challenge()
        token = secrets.token_hex(12)
        with self._lock:
            self.sessions.add(token)
        return True, {"Set-Cookie": f"-http-session-={token}; Path=/; HttpOnly"}

    def _challenge(self) -> dict[str, str]:
        if self.version == 7:
            return {"WWW-Authenticate": 'Basic realm="RWS"'}
        nonce = secrets.token_hex(16)
        with self._lock:
            self._nonces.add(nonce)
        return {"WWW-Authenticate": f'Digest realm="{DIGEST_REALM}", domain="", qop="auth", nonce="{nonce}", '
                                    'algorithm=MD5, stale=FALSE'}

    # ------------------------------------------------------------------ resources
    def handle(self, method: str, path: str, query: dict[str, str], form: dict[str, str]) -> tuple[int, Any]:
        """One authenticated RWS call on the controller; (status, JSON body or None)."""
        robot = self.robot
        v6 = self.version == 6
        action = query.get("action")

        def state(kind: str, **values: Any) -> dict[str, Any]:
            item = {"_type": kind, "_title": kind.split("-")[-1], **values}
            return {"_embedded": {"_state": [item]}} if v6 else {"state": [item]}

        def error(status: int, message: str) -> tuple[int, Any]:
            return status, {"status": {"code": -1, "msg": message}}

        if path in ("/rw/panel/ctrlstate", "/rw/panel/ctrl-state"):
            if (path == "/rw/panel/ctrlstate") != v6:
                return error(404, "no such resource in this RobotWare")
            if method == "GET":
                return 200, state("pnl-ctrlstate", ctrlstate=robot.ctrl_state)
            if v6 and action != "setctrlstate":
                return error(400, "unknown action")
            wanted = form.get("ctrl-state")
            if wanted not in ("motoron", "motoroff"):
                return error(400, f"bad ctrl-state {wanted!r}")
            robot.set_motors(wanted == "motoron")
            return 204, None
        if path == "/rw/panel/opmode" and method == "GET":
            return 200, state("pnl-opmode", opmode="AUTO")
        if path == "/rw/rapid/execution" and method == "GET":
            return 200, state("rap-execution", ctrlexecstate="running" if robot.rapid_running else "stopped",
                              cycle="once")
        if path.startswith("/rw/rapid/execution") and method == "POST":
            op = action if v6 else path.rsplit("/", 1)[-1]
            if v6 and path != "/rw/rapid/execution" or not v6 and path not in (
                    "/rw/rapid/execution/start", "/rw/rapid/execution/stop"):
                return error(404, "no such resource in this RobotWare")
            if op == "start":
                if not robot.motors_on:
                    return error(400, "Operation not allowed: motors are off")
                robot.rapid_running = True
                return 204, None
            if op == "stop":
                robot.rapid_running = False
                return 204, None
            return error(400, f"unknown action {op!r}")
        if path.startswith("/rw/iosystem/signals/"):
            rest = path[len("/rw/iosystem/signals/"):]
            write = (method == "POST" and (action == "set" if v6 else rest.endswith("/set-value")))
            if write and not v6:
                rest = rest[: -len("/set-value")]
            key = signal_key(rest)
            if key not in robot.signals:
                return error(404, f"no signal {key!r}")
            if method == "GET":
                return 200, state("ios-signal", name=key.rsplit("/", 1)[-1], lvalue=str(robot.signals[key]), type="DO")
            if not write:
                return error(400, "unknown action")
            try:
                value = int(form.get("lvalue", ""))
            except ValueError:
                return error(400, "lvalue must be 0 or 1")
            if value not in (0, 1):
                return error(400, "lvalue must be 0 or 1")
            robot.set_signal(key, value)
            return 204, None
        return error(404, f"no resource {path}")
