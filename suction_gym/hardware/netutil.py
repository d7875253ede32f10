"""Kernel receive time stamps for UDP sockets (Linux ``SO_TIMESTAMPNS``), for latency measurements.

A Python thread may be scheduled late after a datagram arrived (another thread holds
the GIL, or the process waits for a core); the kernel's time stamp says when the
datagram reached the socket, which is what a reply latency is about. Where the
option is missing, the user-space clock is the fallback.
"""

from __future__ import annotations

import socket
import struct
import time

SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux value
_TIMESPEC = struct.Struct("@ll")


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
