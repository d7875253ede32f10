"""ABB Robot Web Services client: RobotWare 6 (HTTP, Digest) and 7 (HTTPS, Basic), one interface.

What the real env needs of the controller: its state (motors on or off, operating
mode), RAPID execution (state, start, stop) and a digital output (the vacuum valve),
written and read back. Every call has a timeout, is logged (method, path, body,
status, response; never the credentials) and raises :class:`RwsError` on failure,
:class:`RwsAuthError` when the controller refuses the credentials.

The two generations differ in transport and spelling:

| what             | RobotWare 6 (RWS 1.0)                       | RobotWare 7 (RWS 2.0)                         |
|------------------|---------------------------------------------|-----------------------------------------------|
| transport, auth  | HTTP, Digest (realm validusers@robapi.abb)  | HTTPS, Basic                                  |
| format           | ``?json=1``                                 | ``Accept: application/hal+json;v=2.0``        |
| controller state | GET/POST ``/rw/panel/ctrlstate`` (+ action) | GET/POST ``/rw/panel/ctrl-state``             |
| RAPID start/stop | POST ``/rw/rapid/execution?action=start``   | POST ``/rw/rapid/execution/start``            |
| signal write     | POST ``/rw/iosystem/signals/P?action=set``  | POST ``/rw/iosystem/signals/P/set-value``     |

Both keep the session cookies the controller sets, so that Digest's challenge is
answered once per session rather than once per call.
"""

from __future__ import annotations

import base64
import hashlib
import http.client
import json
import os
import re
import ssl
import time
import urllib.parse
from dataclasses import dataclass
from typing import Any

from suction_gym.hardware.log import CallLog

DIGEST_REALM = "validusers@robapi.abb"
RW6_DEFAULT_USER = ("Default User", "robotics")
RW7_DEFAULT_USER = ("Admin", "robotics")


class RwsError(RuntimeError):
    """An RWS call failed (transport error, timeout or an error status)."""

    def __init__(self, message: str, status: int | None = None) -> None:
        super().__init__(message)
        self.status = status


class RwsAuthError(RwsError):
    """The controller refused the credentials (HTTP 401)."""


@dataclass(frozen=True)
class RwsConfig:
    """Where the controller is and how to talk to it.

    ``signal`` is the vacuum output's path under ``/rw/iosystem/signals/`` (e.g.
    ``Local/DRV_1/DO_VACUUM`` on RobotWare 6, ``EtherCAT/DSQC1030/DO_VACUUM`` or just the
    signal name on RobotWare 7). ``username``/``password`` empty: the generation's
    default user.
    """

    host: str = "127.0.0.1"
    port: int | None = None  # None: 80 (RW6) or 443 (RW7)
    version: int = 6
    username: str = ""
    password: str = ""
    timeout: float = 2.0
    verify_tls: bool = False  # controllers ship self-signed certificates
    ca_file: str | None = None  # verify against this certificate (implies verify_tls)
    vacuum_signal: str = "Local/DRV_1/DO_VACUUM"
    vacuum_active_value: int = 1


def _find(value: Any, key: str) -> Any:
    """The first value of ``key`` anywhere in a decoded JSON document."""
    if isinstance(value, dict):
        if key in value:
            return value[key]
        for item in value.values():
            found = _find(item, key)
            if found is not None:
                return found
    elif isinstance(value, list):
        for item in value:
            found = _find(item, key)
            if found is not None:
                return found
    return None


def parse_challenge(header: str) -> dict[str, str]:
    """The parameters of a ``WWW-Authenticate: Digest ...`` header."""
    _, _, params = header.partition(" ")
    return {k.lower(): v1 if v1 else v2 for k, v1, v2 in re.findall(r'(\w+)=(?:"([^"]*)"|([^,\s]+))', params)}


def digest_response(username: str, password: str, method: str, uri: str, challenge: dict[str, str], nc: int,
                    cnonce: str) -> str:
    """The ``Authorization: Digest ...`` value (RFC 2617, MD5, qop=auth) for one request."""
    realm, nonce = challenge.get("realm", ""), challenge.get("nonce", "")
    ha1 = hashlib.md5(f"{username}:{realm}:{password}".encode()).hexdigest()  # noqa: S324  (the protocol's hash)
    ha2 = hashlib.md5(f"{method}:{uri}".encode()).hexdigest()  # noqa: S324
    qop = "auth" if "auth" in challenge.get("qop", "auth").split(",") else None
    if qop:
        response = hashlib.md5(f"{ha1}:{nonce}:{nc:08x}:{cnonce}:{qop}:{ha2}".encode()).hexdigest()  # noqa: S324
    else:
        response = hashlib.md5(f"{ha1}:{nonce}:{ha2}".encode()).hexdigest()  # noqa: S324
    parts = [f'username="{username}"', f'realm="{realm}"', f'nonce="{nonce}"', f'uri="{uri}"',
             f'response="{response}"', 'algorithm="MD5"']
    if "opaque" in challenge:
        parts.append(f'opaque="{challenge["opaque"]}"')
    if qop:
        parts += [f"qop={qop}", f"nc={nc:08x}", f'cnonce="{cnonce}"']
    return "Digest " + ", ".join(parts)


def tls_context(config: RwsConfig) -> ssl.SSLContext:
    """The TLS context for a controller: its certificate file, the system's CAs, or none (self-signed)."""
    if config.ca_file:
        return ssl.create_default_context(cafile=config.ca_file)
    if config.verify_tls:
        return ssl.create_default_context()
    context = ssl.create_default_context()  # controllers ship self-signed certificates: encrypt, do not verify
    context.check_hostname = False
    context.verify_mode = ssl.CERT_NONE
    return context


class RwsClient:
    """One RWS session with a controller (see the module docstring)."""

    def __init__(self, config: RwsConfig, log: CallLog | None = None) -> None:
        if config.version not in (6, 7):
            raise ValueError(f"RWS version must be 6 or 7 (RobotWare generation), got {config.version}")
        self.config = config
        self.log = log or CallLog(None)
        default = RW6_DEFAULT_USER if config.version == 6 else RW7_DEFAULT_USER
        self._user = config.username or default[0]
        self._password = config.password or default[1]
        self.port = config.port or (80 if config.version == 6 else 443)
        self._connection: http.client.HTTPConnection | None = None
        self._cookies: dict[str, str] = {}
        self._challenge: dict[str, str] | None = None
        self._nc = 0
        self.calls = 0

    # ------------------------------------------------------------------ transport
    def _connect(self) -> http.client.HTTPConnection:
        if self._connection is None:
            cfg = self.config
            if cfg.version == 7:
                self._connection = http.client.HTTPSConnection(cfg.host, self.port, timeout=cfg.timeout,
                                                               context=tls_context(cfg))
            else:
                self._connection = http.client.HTTPConnection(cfg.host, self.port, timeout=cfg.timeout)
        return self._connection

    def close(self) -> None:
        """Close the connection (the controller ends the session after its timeout)."""
        if self._connection is not None:
            self._connection.close()
            self._connection = None

    def _headers(self, method: str, path: str, body: bytes | None) -> dict[str, str]:
        headers = {"Connection": "keep-alive"}
        if self.config.version == 7:
            headers["Accept"] = "application/hal+json;v=2.0"
            token = base64.b64encode(f"{self._user}:{self._password}".encode()).decode()
            headers["Authorization"] = f"Basic {token}"
            if body is not None:
                headers["Content-Type"] = "application/x-www-form-urlencoded;v=2.0"
        else:
            if body is not None:
                headers["Content-Type"] = "application/x-www-form-urlencoded"
            if self._challenge is not None and not self._cookies:
                self._nc += 1
                headers["Authorization"] = digest_response(self._user, self._password, method, path,
                                                           self._challenge, self._nc, os.urandom(8).hex())
        if self._cookies:
            headers["Cookie"] = "; ".join(f"{k}={v}" for k, v in self._cookies.items())
        return headers

    def _exchange(self, method: str, path: str, body: bytes | None) -> tuple[int, dict[str, str], bytes]:
        for attempt in (0, 1):
            connection = self._connect()
            try:
                connection.request(method, path, body=body, headers=self._headers(method, path, body))
                response = connection.getresponse()
                data = response.read()
                headers = {k.lower(): v for k, v in response.getheaders()}
                for value in response.headers.get_all("Set-Cookie") or []:
                    name, _, rest = value.partition("=")
                    self._cookies[name.strip()] = rest.split(";", 1)[0].strip()
                if response.getheader("Connection", "").lower() == "close":
                    self.close()
                return response.status, headers, data
            except (http.client.RemoteDisconnected, ConnectionResetError, BrokenPipeError):
                self.close()  # a stale keep-alive connection: retry once on a fresh one
                if attempt:
                    raise
            except OSError:
                self.close()
                raise
        raise AssertionError("unreachable")

    def request(self, method: str, path: str, data: dict[str, Any] | None = None) -> tuple[int, bytes]:
        """One call, authenticated, logged, with the config's timeout; returns (status, body)."""
        body = urllib.parse.urlencode(data).encode() if data is not None else None
        start = time.monotonic()
        record: dict[str, Any] = {"method": method, "path": path, "body": data}
        self.calls += 1
        try:
            status, headers, payload = self._exchange(method, path, body)
            if status == 401 and self.config.version == 6:
                challenge = headers.get("www-authenticate", "")
                if challenge.lower().startswith("digest"):
                    self._challenge = parse_challenge(challenge)
                    self._cookies.clear()
                    status, headers, payload = self._exchange(method, path, body)
        except (OSError, http.client.HTTPException) as error:
            record.update(error=repr(error), elapsed=time.monotonic() - start)
            self.log.write(record)
            raise RwsError(f"RWS {method} {path}: {error!r}") from error
        record.update(status=status, response=payload[:2000].decode("utf-8", "replace"),
                      elapsed=time.monotonic() - start)
        self.log.write(record)
        if status == 401:
            self._cookies.clear()
            raise RwsAuthError(f"RWS {method} {path}: authentication refused (401) for user {self._user!r}", status)
        if status >= 300:
            message = payload[:300].decode("utf-8", "replace")
            raise RwsError(f"RWS {method} {path}: HTTP {status} {message}", status)
        return status, payload

    def _get_value(self, path6: str, path7: str, key: str) -> str:
        if self.config.version == 6:
            path = path6 + ("&" if "?" in path6 else "?") + "json=1"
        else:
            path = path7
        _, payload = self.request("GET", path)
        try:
            value = _find(json.loads(payload), key)
        except ValueError as error:
            raise RwsError(f"RWS GET {path}: not JSON: {error}") from error
        if value is None:
            raise RwsError(f"RWS GET {path}: no {key!r} in the answer")
        return str(value)

    # ------------------------------------------------------------------ controller
    def controller_state(self) -> str:
        """``motoron``, ``motoroff``, ``guardstop``, ``emergencystop``, ``init``, ``sysfail``..."""
        return self._get_value("/rw/panel/ctrlstate", "/rw/panel/ctrl-state", "ctrlstate")

    def operation_mode(self) -> str:
        """``AUTO``, ``MANR`` or ``MANF``."""
        return self._get_value("/rw/panel/opmode", "/rw/panel/opmode", "opmode")

    def set_motors(self, on: bool) -> None:
        """Motors on or off (the controller allows it in AUTO only)."""
        data = {"ctrl-state": "motoron" if on else "motoroff"}
        if self.config.version == 6:
            self.request("POST", "/rw/panel/ctrlstate?action=setctrlstate", data)
        else:
            self.request("POST", "/rw/panel/ctrl-state", data)

    # ------------------------------------------------------------------ RAPID
    def rapid_state(self) -> str:
        """``running`` or ``stopped``."""
        return self._get_value("/rw/rapid/execution", "/rw/rapid/execution", "ctrlexecstate")

    def start_rapid(self) -> None:
        """Start RAPID execution from the program pointer, once, all tasks."""
        data = {"regain": "continue", "execmode": "continue", "cycle": "once", "condition": "none",
                "stopatbp": "disabled", "alltaskbytsp": "false"}
        if self.config.version == 6:
            self.request("POST", "/rw/rapid/execution?action=start", data)
        else:
            self.request("POST", "/rw/rapid/execution/start?mastership=implicit", data)

    def stop_rapid(self) -> None:
        """Stop RAPID execution (normal stop, all tasks)."""
        data = {"stopmode": "stop", "usetsp": "normal"}
        if self.config.version == 6:
            self.request("POST", "/rw/rapid/execution?action=stop", data)
        else:
            self.request("POST", "/rw/rapid/execution/stop?mastership=implicit", data)

    # ------------------------------------------------------------------ I/O
    def _signal_path(self, signal: str) -> str:
        return "/rw/iosystem/signals/" + "/".join(urllib.parse.quote(p) for p in signal.strip("/").split("/"))

    def read_signal(self, signal: str) -> int:
        """A digital signal's value (0 or 1)."""
        path = self._signal_path(signal)
        value = self._get_value(path, path, "lvalue")
        try:
            return int(float(value))
        except ValueError as error:
            raise RwsError(f"signal {signal}: lvalue {value!r} is not a number") from error

    def write_signal(self, signal: str, value: int, verify: bool = True) -> None:
        """Set a digital output, then read it back (``verify``); raises when it did not take."""
        path = self._signal_path(signal)
        data = {"lvalue": int(value)}
        if self.config.version == 6:
            self.request("POST", path + "?action=set", data)
        else:
            self.request("POST", path + "/set-value", data)
        if verify:
            actual = self.read_signal(signal)
            if actual != int(value):
                raise RwsError(f"signal {signal}: wrote {int(value)}, read back {actual}")

    def set_vacuum(self, on: bool) -> None:
        """The vacuum valve's output, read back."""
        active = self.config.vacuum_active_value
        self.write_signal(self.config.vacuum_signal, active if on else 1 - active)

    def vacuum(self) -> bool:
        """Whether the vacuum output is active."""
        return self.read_signal(self.config.vacuum_signal) == self.config.vacuum_active_value
