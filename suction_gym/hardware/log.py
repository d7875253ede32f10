"""Replay logs: every datagram (binary framed) and every RWS call (JSON lines).

A datagram log is a flat file of frames ``<d B B H`` (monotonic time in s, channel,
direction, payload length) followed by the payload bytes, written through a buffer
and flushed on close; :func:`read_datagrams` reads it back for replay or analysis.
Writers are thread-safe; a ``None`` path gives a writer that does nothing, so the
drivers log unconditionally.
"""

from __future__ import annotations

import json
import struct
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

_FRAME = struct.Struct("<dBBH")

#: channel codes
EGM, RDT, NETFT_HTTP = 1, 2, 3
CHANNEL_NAMES = {EGM: "egm", RDT: "rdt", NETFT_HTTP: "netft_http"}
#: direction codes
RX, TX = 0, 1


@dataclass(frozen=True)
class LoggedDatagram:
    """One logged datagram."""

    time: float
    channel: int
    direction: int
    payload: bytes


class DatagramLog:
    """Append-only datagram log; ``path=None`` logs nothing."""

    def __init__(self, path: str | Path | None) -> None:
        self.path = Path(path) if path is not None else None
        self._lock = threading.Lock()
        self._file = None
        self.count = 0
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "ab", buffering=1 << 16)  # noqa: SIM115  (closed in close())

    @property
    def enabled(self) -> bool:
        return self._file is not None

    def write(self, channel: int, direction: int, payload: bytes, t: float | None = None) -> None:
        """Log one datagram (payloads longer than 65535 bytes are cut)."""
        file = self._file
        if file is None:
            return
        payload = bytes(payload[:0xFFFF])
        frame = _FRAME.pack(time.monotonic() if t is None else t, channel, direction, len(payload)) + payload
        with self._lock:
            if self._file is not None:
                self._file.write(frame)
                self.count += 1

    def flush(self) -> None:
        with self._lock:
            if self._file is not None:
                self._file.flush()

    def close(self) -> None:
        with self._lock:
            if self._file is not None:
                self._file.close()
                self._file = None


def read_datagrams(path: str | Path) -> Iterator[LoggedDatagram]:
    """The datagrams of a log in order; stops at a truncated last frame."""
    data = Path(path).read_bytes()
    offset = 0
    while offset + _FRAME.size <= len(data):
        t, channel, direction, length = _FRAME.unpack_from(data, offset)
        offset += _FRAME.size
        if offset + length > len(data):
            break
        yield LoggedDatagram(t, channel, direction, data[offset:offset + length])
        offset += length


class CallLog:
    """JSON-lines log of request/response calls (RWS, HTTP); ``path=None`` logs nothing."""

    def __init__(self, path: str | Path | None) -> None:
        self.path = Path(path) if path is not None else None
        self._lock = threading.Lock()
        self._file = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "a", encoding="utf-8")  # noqa: SIM115  (closed in close())
        self.count = 0

    def write(self, record: dict[str, Any]) -> None:
        if self._file is None:
            return
        line = json.dumps({"t": time.monotonic(), **record}, default=str)
        with self._lock:
            if self._file is not None:
                self._file.write(line + "\n")
                self._file.flush()
                self.count += 1

    def close(self) -> None:
        with self._lock:
            if self._file is not None:
                self._file.close()
                self._file = None


def read_calls(path: str | Path) -> list[dict[str, Any]]:
    """The records of a call log."""
    return [json.loads(line) for line in Path(path).read_text(encoding="utf-8").splitlines() if line.strip()]
