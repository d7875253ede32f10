"""Helpers the wire drivers (and the twin's fake devices) share: datagrams, sequence numbers, processes.

- :class:`MalformedDatagram`, the one error every parser raises on bad bytes;
- 32-bit sequence numbers that wrap (RDT's ``rdt_sequence``, EGM's ``seqno``);
- kernel receive time stamps for UDP sockets (Linux ``SO_TIMESTAMPNS``), for latency
  measurements: a Python thread may be scheduled late after a datagram arrived (another
  thread holds the GIL, or the process waits for a core); the kernel's time stamp says
  when the datagram reached the socket, which is what a reply latency is about. Where
  the option is missing, the user-space clock is the fallback;
- real-time scheduling for a cyclic loop, and starting a child process without
  re-running the caller's ``__main__``.
"""

from __future__ import annotations

import contextlib
import os
import socket
import struct
import sys
import time
import types
from collections.abc import Iterator

SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux value
_TIMESPEC = struct.Struct("@ll")

#: a record this far behind the newest is a restarted stream, not a reordered one
REORDER_WINDOW = 64
#: a jump this far ahead is a restarted stream (or a corrupted record), not a gap
MAX_GAP = 100_000


class MalformedDatagram(ValueError):
    """A datagram that is not a valid message of its protocol (RDT request or record, EGM message)."""


def sequence_delta(new: int, last: int) -> int:
    """Signed distance of two 32-bit sequence numbers, wrap-around aware."""
    d = (new - last) & 0xFFFFFFFF
    return d - (1 << 32) if d >= 1 << 31 else d


def enable_rx_timestamps(sock: socket.socket) -> bool:
    """Ask the kernel to time-stamp received datagrams; False where unsupported."""
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        return True
    except OSError:
        return False


def recv_timestamped(sock: socket.socket, size: int = 4096) -> tuple[bytes, tuple[str, int], float]:
    """(data, sender, receive time on the ``time.time()`` clock) of one datagram."""
    data, ancillary, _, address = sock.recvmsg(size, 64)
    for level, kind, payload in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(payload) >= _TIMESPEC.size:
            sec, nsec = _TIMESPEC.unpack_from(payload)
            return data, address, sec + nsec * 1e-9
    return data, address, time.time()


def set_realtime(priority: int | None) -> str:
    """Give the calling process ``SCHED_FIFO`` at ``priority`` (1-99) where the OS allows; what it got.

    Where it is refused the process asks for a higher nice level instead; None leaves
    the scheduling as it is.
    """
    if priority is None:
        return "normal"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        return f"SCHED_FIFO {int(priority)}"
    except (AttributeError, OSError, ValueError):
        with contextlib.suppress(OSError):
            os.nice(-10)
        return f"normal (SCHED_FIFO {priority} refused)"


@contextlib.contextmanager
def starting_child() -> Iterator[None]:
    """Around a child process's start: hide ``__main__`` and start it at normal scheduling.

    The children's targets live in the package; they need nothing of ``__main__``, and a
    script without an ``if __name__ == "__main__"`` guard would otherwise run again. A
    caller at real-time priority would hand it to the child, which then spends seconds
    importing modules at real-time priority and eats the kernel's real-time budget (all
    real-time tasks are throttled for the rest of the period); each child asks for its own
    priority once it is up (:func:`set_realtime`).
    """
    main = sys.modules.get("__main__")
    sys.modules["__main__"] = types.ModuleType("__main__")
    scheduling = None
    with contextlib.suppress(AttributeError, OSError):
        if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
            scheduling = os.sched_getscheduler(0), os.sched_getparam(0)
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    try:
        yield
    finally:
        if main is not None:
            sys.modules["__main__"] = main
        if scheduling is not None:
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, *scheduling)
