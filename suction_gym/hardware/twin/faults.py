"""The twin's faults: live switches, and the datagram link that applies them.

:class:`TwinFaults` holds a :class:`~suction_gym.hardware.config.TwinFaultConfig` (the
fields are written once, there) and swaps it whole on every change, so a device thread
reading ``faults.egm_loss`` never sees half an update. :class:`FaultyLink` is one
device's UDP sending side: loss, garbage, reordering and delay, in that order, on
every datagram it emits, and a log of what actually left. The calibration faults
(``seal_loss``, ``cup_slip``: one-shot, cleared once applied; ``ft_drift``) act in the
scene (:meth:`~suction_gym.hardware.twin.robot.TwinRobot._apply_calibration_faults`) and in
the F/T box's reading (:meth:`~suction_gym.hardware.twin.netft_box.NetFTBox.sensor_wrench`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import heapq
import json
import math
import socket
import time
from typing import Any

import numpy as np

from suction_gym.hardware.config import TwinFaultConfig
from suction_gym.hardware.drivers import egm_pb
from suction_gym.hardware.log import RDT, TX, DatagramLog


def _convert(name: str, current: Any, value: Any) -> Any:
    """``value`` in the type of the field's current value (strings from HTTP forms and the CLI parsed)."""
    if isinstance(current, bool):
        return value if isinstance(value, bool) else str(value).lower() in ("1", "true", "yes", "on")
    if isinstance(current, int):
        return int(value, 0) if isinstance(value, str) else int(value)
    if isinstance(current, float):
        return float(value)
    if isinstance(current, tuple):
        values = tuple(float(v) for v in (json.loads(value) if isinstance(value, str) else value))
        if len(values) != len(current):
            raise ValueError(f"twin fault {name} needs {len(current)} values, got {len(values)}")
        return values
    return value


def without_fields(data: bytes, paths: str) -> bytes:
    """An ``EgmRobot`` datagram with the fields at ``paths`` (comma-separated, dotted) left out.

    protobuf's Python runtime parses such a message without complaint (proto2 ``required``
    is not enforced), so this is what a controller bug or a corrupted datagram looks like
    to the client.
    """
    message = egm_pb.EgmRobot.FromString(data)
    for path in (p.strip() for p in paths.split(",") if p.strip()):
        *parents, name = path.split(".")
        node = message
        for parent in parents:
            node = getattr(node, parent)
        node.ClearField(name)
    return message.SerializePartialToString()


class TwinFaults:
    """The twin's live fault switches, read as attributes (see :class:`TwinFaultConfig`).

    Setting an attribute or calling :meth:`update` replaces the whole configuration at
    once; unknown names and values of the wrong kind are refused and change nothing.
    """

    def __init__(self, config: TwinFaultConfig | None = None) -> None:
        object.__setattr__(self, "current", config or TwinFaultConfig())

    def __getattr__(self, name: str) -> Any:
        if name == "current":  # not set yet (an unpickled copy): no recursion
            raise AttributeError(name)
        return getattr(self.current, name)

    def __setattr__(self, name: str, value: Any) -> None:
        self.update(**{name: value})

    def update(self, **values: Any) -> None:
        """Set faults by name, all or none."""
        known = {f.name for f in dataclasses.fields(TwinFaultConfig)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise KeyError(f"unknown twin fault(s) {unknown}; known: {sorted(known)}")
        current = self.current
        converted = {name: _convert(name, getattr(current, name), value) for name, value in values.items()}
        if converted.get("egm_missing"):
            try:
                without_fields(egm_pb.EgmRobot().SerializePartialToString(), converted["egm_missing"])
            except (AttributeError, ValueError) as error:
                raise ValueError(f"twin fault egm_missing: no field {converted['egm_missing']!r} in EgmRobot "
                                 f"({error})") from error
        object.__setattr__(self, "current", dataclasses.replace(current, **converted))

    def reset(self) -> None:
        """All faults off."""
        object.__setattr__(self, "current", TwinFaultConfig())

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self.current)


class FaultyLink:
    """A device's UDP sender through the fault model (loss, garbage, reordering, delay), logged.

    Args:
        sock: the device's socket (datagrams leave from its address).
        log: where every datagram that leaves is logged.
        channel: the log's channel code (``EGM`` or ``RDT``).
        rng: the fault draws.
    """

    def __init__(self, sock: socket.socket, log: DatagramLog, channel: int, rng: np.random.Generator) -> None:
        self.sock, self.log, self.channel, self.rng = sock, log, channel, rng
        self._heap: list[tuple[float, int, bytes, tuple[str, int]]] = []
        self._count = 0
        self._held: tuple[bytes, tuple[str, int]] | None = None  # one datagram held back to swap order

    def send(self, data: bytes, address: tuple[str, int]) -> None:
        """Send now, no faults (a refused or unreachable address is the network's business)."""
        with contextlib.suppress(OSError):
            self.sock.sendto(data, address)
        self.log.write(self.channel, TX, data)

    def emit(self, data: bytes, address: tuple[str, int], loss: float = 0.0, reorder: float = 0.0,
             delay: float = 0.0, garbage: float = 0.0) -> None:
        """Send one datagram through the fault model."""
        rng = self.rng
        if loss and rng.random() < loss:
            return
        if garbage and rng.random() < garbage:
            size = int(rng.integers(1, 80))
            if self.channel == RDT and size % 36 == 0:
                size += 1  # record-sized noise is a record: RDT has no checksum, only the status word
            data = rng.bytes(size)
        if self._held is not None:  # a held datagram goes after this one
            held, self._held = self._held, None
            self._deliver(data, address, delay)
            self._deliver(held[0], held[1], delay)
            return
        if reorder and rng.random() < reorder:
            self._held = (data, address)
            return
        self._deliver(data, address, delay)

    def _deliver(self, data: bytes, address: tuple[str, int], delay: float) -> None:
        if delay > 0:
            self._count += 1
            heapq.heappush(self._heap, (time.monotonic() + delay, self._count, data, address))
        else:
            self.send(data, address)

    def send_due(self, now: float) -> None:
        """Send the delayed datagrams whose time has come."""
        while self._heap and self._heap[0][0] <= now:
            _, _, data, address = heapq.heappop(self._heap)
            self.send(data, address)

    def next_time(self) -> float:
        """When the next delayed datagram is due (inf if none)."""
        return self._heap[0][0] if self._heap else math.inf
