"""A safe first contact with a rig: placeholder addresses refuse, connection errors say where and what to check.

``configs/real/irb120.yaml`` is a template: its addresses are placeholders in angle
brackets (``"<controller's address>"``) until the operator fills in the rig's, and
:func:`check_rig_addresses` refuses such a config before any socket opens, naming every
key still to set. A filled-in template keeps ``dry_run: true`` (the env connects and
observes, never moves or switches anything) until the operator sets it false.

:func:`explain_connection_error` turns what the drivers raise when a device is not
there (connection refused, a port already bound, an address this machine does not
have, a device that stays silent) into one message naming the device, the host and
port that failed, the config keys and what to check; :func:`explained_connection_errors`
applies it around a block (a rig's connect, an episode's first reset).
"""

from __future__ import annotations

import contextlib
import errno
import re
import socket
import urllib.error
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

from suction_gym.config import ConfigError

if TYPE_CHECKING:
    from suction_gym.hardware.config import RealRigConfig

#: The rig's address keys (section, field): each must name a real host before the env connects.
ADDRESS_KEYS: tuple[tuple[str, str], ...] = (
    ("egm", "host"), ("egm", "controller_host"), ("netft", "host"), ("netft", "local_host"), ("rws", "host"))

#: What each address key holds, for the refusal's message.
_MEANING = {"egm.host": "this PC's address on the controller's network", "egm.controller_host": "the controller's",
            "netft.host": "the Net F/T box's", "netft.local_host": "this PC's address on the box's network",
            "rws.host": "the controller's"}

#: What a template's placeholder looks like: empty, in angle brackets, or a FILL-IN / CHANGE-ME word.
_PLACEHOLDER = re.compile(r"^\s*$|<.*>|\b(fill[-_ ]?in|change[-_ ]?me|todo|xxx)\b", re.IGNORECASE)


class RigUnreachableError(ConnectionError):
    """A rig's device could not be reached; the message names it, its host and port and what to check."""


def is_placeholder(value: Any) -> bool:
    """Whether an address value is a template's placeholder (or missing), not a host."""
    return value is None or not isinstance(value, str) or bool(_PLACEHOLDER.search(value))


def placeholder_keys(rig: RealRigConfig) -> list[str]:
    """The address keys (``section.field``) of ``rig`` that still hold a placeholder."""
    return [f"{section}.{name}" for section, name in ADDRESS_KEYS
            if is_placeholder(getattr(getattr(rig, section), name))]


def check_rig_addresses(rig: RealRigConfig, where: str | None = None) -> None:
    """Refuse a rig whose addresses are still the template's placeholders, before anything connects.

    Raises:
        ConfigError: naming every key to set and what it should hold.
    """
    keys = placeholder_keys(rig)
    if keys:
        missing = ", ".join(f"{key} ({_MEANING[key]})" for key in keys)
        raise ConfigError(f"{where or f'rig {rig.name!r}'}: fill in the rig's addresses first; still placeholders: "
                          f"{missing}; nothing was connected")


def _rws_port(rig: RealRigConfig) -> int:
    port = rig.rws.port
    return int(port) if port is not None else (80 if int(getattr(rig.rws, "version", 6)) == 6 else 443)


def _device(rig: RealRigConfig, text: str, error: BaseException) -> tuple[str, str, int, str]:
    """(device, host, port, config keys) that an error most likely came from."""
    name = type(error).__name__
    lowered = text.lower()
    if name == "RwsError" or "rws" in lowered or "/rw/" in lowered:
        return "the controller's RWS", rig.rws.host, _rws_port(rig), "rws.host, rws.port"
    if "netftapi" in lowered or "calibration" in lowered and "http" in lowered:
        return "the Net F/T box's web server", rig.netft.host, rig.netft.http_port, "netft.host, netft.http_port"
    if "egm" in lowered:
        return "the EGM port on this PC", rig.egm.host, rig.egm.port, "egm.host, egm.port, egm.controller_host"
    if "f/t" in lowered or "rdt" in lowered or "netft" in lowered:
        return "the Net F/T box (RDT)", rig.netft.host, rig.netft.rdt_port, "netft.host, netft.rdt_port, " \
            "netft.local_host"
    return "the rig", rig.rws.host, _rws_port(rig), "the address keys"


def _errno_of(error: BaseException) -> int | None:
    for item in (error, getattr(error, "reason", None), error.__cause__, error.__context__):
        if isinstance(item, OSError) and item.errno is not None:
            return item.errno
    match = re.search(r"\b(?:OSError|ConnectionRefusedError|socket\.gaierror)\((-?\d+),", str(error))
    return int(match.group(1)) if match else None


def explain_connection_error(rig: RealRigConfig, error: BaseException) -> str | None:
    """One message for a connection failure (None when ``error`` is not one): device, host:port, keys, checks."""
    text = " ".join(str(error).split())
    code = _errno_of(error)
    lowered = text.lower()
    twin = f"python scripts/twin.py --config {rig.name}" if rig.name else "python scripts/twin.py"
    if code == errno.EADDRINUSE or "address already in use" in lowered:
        cause = ("the port is busy: another env, twin or program on this PC holds it (close it, or choose "
                 "another port in the config and on the controller)")
    elif code == errno.EADDRNOTAVAIL or "cannot assign requested address" in lowered:
        cause = "this PC has no such address: set it to this PC's address on the rig's network (ip addr)"
    elif code == errno.ECONNREFUSED or "connection refused" in lowered:
        cause = (f"nothing answers there: is the device (or the loopback twin: {twin}) running, "
                 "is the address right, is the port the device's?")
    elif (code in (errno.ETIMEDOUT, errno.EHOSTUNREACH, errno.ENETUNREACH) or isinstance(error, socket.timeout)
          or "timed out" in lowered or "did not come up" in lowered or "no f/t records" in lowered
          or "within" in lowered and ("egm" in lowered or "f/t" in lowered)):
        cause = (f"no answer in time: is the device on and cabled (or the twin running: {twin}), is the "
                 "address right, does a firewall drop UDP, is the controller's RAPID program running EGM?")
    elif isinstance(error, (socket.gaierror, urllib.error.URLError)) or code in (socket.EAI_NONAME,):
        cause = "the address does not resolve or is not reachable: check it"
    else:
        return None
    device, host, port, keys = _device(rig, text, error)
    return f"cannot reach {device} at {host}:{port} ({keys}): {cause} [{text}]"


@contextlib.contextmanager
def explained_connection_errors(rig: RealRigConfig) -> Iterator[None]:
    """Re-raise a connection failure inside the block as :class:`RigUnreachableError` with its explanation."""
    try:
        yield
    except (OSError, RuntimeError, urllib.error.URLError) as error:
        if isinstance(error, RigUnreachableError):
            raise
        message = explain_connection_error(rig, error)
        if message is None:
            raise
        raise RigUnreachableError(message) from error


__all__ = ["ADDRESS_KEYS", "RigUnreachableError", "check_rig_addresses", "explain_connection_error",
           "explained_connection_errors", "is_placeholder", "placeholder_keys"]
