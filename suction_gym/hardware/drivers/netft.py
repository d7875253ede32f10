"""ATI Net F/T client: the RDT protocol over UDP (port 49152) and the box's ``/netftapi2.xml``.

RDT requests are 8 bytes, big-endian ``>HHI``: header 0x1234, command, sample count
(0: stream until told to stop). Records are 36 bytes, ``>III6i``: rdt_sequence,
ft_sequence, status, then Fx, Fy, Fz, Tx, Ty, Tz in counts. Counts per force and per
torque unit, and the units, come from the box's ``netftapi2.xml`` (``cfgcpf``,
``cfgcpt``, ``scfgfu``, ``scfgtu``) or the config; :class:`NetFTCalibration` turns
counts into N and N m. The status word is 0 when healthy; bit 17 is saturation and
every other set bit an error, so any non-zero status is a fault.

:class:`NetFTClient` receives the stream on its own thread: malformed datagrams are
counted and dropped, gaps in rdt_sequence are counted, late (reordered) and duplicate
records are counted and dropped so that the newest record always wins, and the last
``buffer_size`` samples are kept, in SI units of the sensor frame, for the wrench
pipeline to average. A faulty record's sample is kept too (a saturated gauge must not
vanish from the average the wrench limits see) and counted in ``stats.faults``, which
only grows: a reader compares it with the count it last saw, so no error between two
reads is missed.
"""

from __future__ import annotations

import contextlib
import functools
import socket
import struct
import threading
import time
import urllib.request
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from suction_gym.hardware.drivers.netutil import MAX_GAP, REORDER_WINDOW, MalformedDatagram, sequence_delta
from suction_gym.hardware.log import RDT, RX, TX, CallLog, DatagramLog

RDT_PORT = 49152
RDT_HEADER = 0x1234
CMD_STOP = 0x0000
CMD_START_REALTIME = 0x0002
CMD_START_BUFFERED = 0x0003
CMD_SET_SOFTWARE_BIAS = 0x0042

REQUEST = struct.Struct(">HHI")
RECORD = struct.Struct(">III6i")

#: status bit 17: a gauge is saturated; every other set bit is an error too
STATUS_SATURATION = 1 << 17

#: SI factor of each force and torque unit of the box (strings of netftapi2.xml, codes of older firmware),
#: keyed by :func:`unit_key` (lower case, no spaces, "-" between factors)
FORCE_UNITS = {"n": 1.0, "lbf": 4.4482216152605, "klbf": 4448.2216152605, "kn": 1000.0, "kgf": 9.80665,
               "gf": 0.00980665}
TORQUE_UNITS = {"n-m": 1.0, "n-mm": 1e-3, "n-cm": 1e-2, "lbf-in": 0.1129848290276167, "lbf-ft": 1.3558179483314004,
                "kn-m": 1000.0, "kgf-cm": 0.0980665, "kgf-m": 9.80665, "gf-cm": 0.0000980665,
                "ozf-in": 0.00706155181422604}
#: other spellings seen in box configurations and other parsers -> the key above
UNIT_ALIASES = {"newton": "n", "newtons": "n", "lb": "lbf", "lbs": "lbf", "klb": "klbf", "kg": "kgf", "g": "gf",
                "nm": "n-m", "nmm": "n-mm", "ncm": "n-cm", "knm": "kn-m", "lbin": "lbf-in", "lb-in": "lbf-in",
                "in-lb": "lbf-in", "in-lbf": "lbf-in", "inlb": "lbf-in", "lbft": "lbf-ft", "lb-ft": "lbf-ft",
                "ft-lb": "lbf-ft", "ft-lbf": "lbf-ft", "ftlb": "lbf-ft", "kg-cm": "kgf-cm", "kgcm": "kgf-cm",
                "kgfcm": "kgf-cm", "kg-m": "kgf-m", "kgm": "kgf-m", "g-cm": "gf-cm", "gcm": "gf-cm", "oz-in": "ozf-in",
                "ozin": "ozf-in", "in-oz": "ozf-in"}


def unit_key(unit: str) -> str:
    """The unit tables' key of a unit string: ``"N m"``, ``"N*m"``, ``"N·m"``, ``"Nm"`` are all ``"n-m"``."""
    key = unit.strip().lower()
    for separator in (" ", "*", "\u00b7", ".", "_"):
        key = key.replace(separator, "-")
    while "--" in key:
        key = key.replace("--", "-")
    return UNIT_ALIASES.get(key, key)


FORCE_UNIT_CODES = {1: "lbf", 2: "N", 3: "klbf", 4: "kN", 5: "kgf", 6: "gf"}
TORQUE_UNIT_CODES = {1: "lbf-in", 2: "lbf-ft", 3: "N-m", 4: "N-mm", 5: "kgf-cm", 6: "kN-m"}


def _resolve(host: str) -> str:
    """The IPv4 address of a host name (as a datagram's sender reads), the name itself if it does not resolve."""
    try:
        return socket.gethostbyname(host)
    except OSError:
        return host


class NetFTError(RuntimeError):
    """The Net F/T box could not be reached or answered nonsense."""


def pack_request(command: int, sample_count: int = 0) -> bytes:
    """An 8-byte RDT request."""
    return REQUEST.pack(RDT_HEADER, command, sample_count)


def parse_request(data: bytes) -> tuple[int, int]:
    """(command, sample count) of an RDT request; raises :class:`MalformedDatagram`."""
    if len(data) != REQUEST.size:
        raise MalformedDatagram(f"RDT request of {len(data)} bytes, expected {REQUEST.size}")
    header, command, count = REQUEST.unpack(data)
    if header != RDT_HEADER:
        raise MalformedDatagram(f"RDT request header 0x{header:04x}, expected 0x{RDT_HEADER:04x}")
    return command, count


@dataclass(frozen=True)
class RdtRecord:
    """One RDT record, values in counts."""

    rdt_sequence: int
    ft_sequence: int
    status: int
    counts: tuple[int, int, int, int, int, int]

    def pack(self) -> bytes:
        return RECORD.pack(self.rdt_sequence, self.ft_sequence, self.status, *self.counts)


def parse_records(data: bytes) -> list[RdtRecord]:
    """The records of an RDT datagram (one in real-time mode, several when buffered)."""
    if len(data) == 0 or len(data) % RECORD.size:
        raise MalformedDatagram(f"RDT datagram of {len(data)} bytes, expected a multiple of {RECORD.size}")
    out = []
    for offset in range(0, len(data), RECORD.size):
        values = RECORD.unpack_from(data, offset)
        out.append(RdtRecord(values[0], values[1], values[2], tuple(values[3:])))  # type: ignore[arg-type]
    return out


def describe_status(status: int) -> str:
    """A short text for a status word."""
    if status == 0:
        return "healthy"
    parts = []
    if status & STATUS_SATURATION:
        parts.append("saturation (bit 17)")
    others = status & ~STATUS_SATURATION
    if others:
        bits = [str(b) for b in range(32) if others >> b & 1]
        parts.append(f"error bit(s) {','.join(bits)}")
    return f"0x{status:08x}: " + "; ".join(parts)


@dataclass(frozen=True)
class NetFTCalibration:
    """Counts per unit and the units: counts -> N and N m."""

    counts_per_force: float
    counts_per_torque: float
    force_unit: str = "N"
    torque_unit: str = "N-m"

    def __post_init__(self) -> None:
        if not (self.counts_per_force > 0 and self.counts_per_torque > 0):
            raise ValueError(f"counts per unit must be positive, got {self.counts_per_force}, "
                             f"{self.counts_per_torque}")
        for kind, unit, table in (("force", self.force_unit, FORCE_UNITS), ("torque", self.torque_unit, TORQUE_UNITS)):
            if unit_key(unit) not in table:
                spellings = sorted(k for k, v in UNIT_ALIASES.items() if v in table)
                raise ValueError(f"unknown {kind} unit {unit!r}; known: {sorted(table)} (or a spelling of one: "
                                 f"{spellings})")

    @functools.cached_property
    def scale(self) -> NDArray[np.float64]:
        """SI per count for Fx..Tz (read-only; computed once: every record of the stream is scaled by it)."""
        f = FORCE_UNITS[unit_key(self.force_unit)] / self.counts_per_force
        t = TORQUE_UNITS[unit_key(self.torque_unit)] / self.counts_per_torque
        scale = np.array([f, f, f, t, t, t])
        scale.setflags(write=False)
        return scale

    def to_si(self, counts: NDArray[np.integer] | tuple[int, ...]) -> NDArray[np.float64]:
        """Counts (6, or N x 6) to N and N m."""
        return np.asarray(counts, dtype=np.float64) * self.scale

    def to_counts(self, wrench: NDArray[np.float64]) -> tuple[int, ...]:
        """N and N m to counts, rounded and clipped to int32 (the twin's direction)."""
        counts = np.clip(np.rint(np.asarray(wrench, dtype=np.float64) / self.scale), -2**31, 2**31 - 1)
        return tuple(int(c) for c in counts)

    @staticmethod
    def from_xml(text: str | bytes) -> NetFTCalibration:
        """From the text of ``netftapi2.xml``."""
        try:
            root = ET.fromstring(text)
        except ET.ParseError as error:
            raise NetFTError(f"netftapi2.xml is not XML: {error}") from error
        values: dict[str, str] = {}
        for element in root.iter():
            tag = element.tag.rsplit("}", 1)[-1].lower()
            if element.text is not None:
                values.setdefault(tag, element.text.strip())
        try:
            cpf = float(values["cfgcpf"])
            cpt = float(values["cfgcpt"])
        except (KeyError, ValueError) as error:
            raise NetFTError(f"netftapi2.xml lacks a numeric cfgcpf/cfgcpt: {error}") from error
        force_unit = values.get("scfgfu") or FORCE_UNIT_CODES.get(int(values.get("cfgfu", "2") or 2), "N")
        torque_unit = values.get("scfgtu") or TORQUE_UNIT_CODES.get(int(values.get("cfgtu", "3") or 3), "N-m")
        try:
            return NetFTCalibration(cpf, cpt, force_unit, torque_unit)
        except ValueError as error:
            raise NetFTError(f"netftapi2.xml: {error}") from error


def fetch_calibration(host: str, port: int = 80, timeout: float = 1.0, log: CallLog | None = None,
                      path: str = "/netftapi2.xml") -> NetFTCalibration:
    """Read the box's active calibration from ``http://host:port/netftapi2.xml``."""
    url = f"http://{host}:{port}{path}"
    start = time.monotonic()
    try:
        with urllib.request.urlopen(url, timeout=timeout) as response:  # noqa: S310  (http to the box only)
            body = response.read(1 << 20)
            status = response.status
    except OSError as error:
        if log is not None:
            log.write({"method": "GET", "url": url, "error": repr(error), "elapsed": time.monotonic() - start})
        raise NetFTError(f"cannot read {url}: {error}") from error
    if log is not None:
        log.write({"method": "GET", "url": url, "status": status, "response": body[:4000].decode("utf-8", "replace"),
                   "elapsed": time.monotonic() - start})
    return NetFTCalibration.from_xml(body)


@dataclass
class NetFTStats:
    """Counters of the stream."""

    received: int = 0  # healthy or not, in order
    malformed: int = 0
    missed: int = 0  # records skipped over by gaps in rdt_sequence
    gaps: int = 0  # gap events
    late: int = 0  # reordered or duplicate records, dropped
    resyncs: int = 0  # sequence restarts followed (a box restart, a corrupted record)
    faults: int = 0  # records with a non-zero status
    foreign: int = 0  # datagrams from anyone but the box, dropped
    last_status: int = 0
    last_fault_status: int = 0
    sent: dict[int, int] = field(default_factory=dict)  # commands sent, by code

    def as_dict(self) -> dict[str, int | dict[int, int]]:
        return {"received": self.received, "malformed": self.malformed, "missed": self.missed, "gaps": self.gaps,
                "late": self.late, "resyncs": self.resyncs, "faults": self.faults, "foreign": self.foreign,
                "last_status": self.last_status,
                "last_fault_status": self.last_fault_status, "sent": dict(self.sent)}


class NetFTClient:
    """Streams RDT records from a Net F/T box on a background thread.

    Args:
        host, port: the box's RDT address.
        calibration: counts -> SI conversion.
        buffer_size: samples kept for averaging.
        log: datagram log (every request sent and datagram received).
        local_host: address to bind (the box answers to the requester's address).
        on_record: optional callback ``(record, wrench_si, t)`` on the receive thread, for every
            in-order record (faulty ones included, after the stats count them).
    """

    def __init__(self, host: str, port: int = RDT_PORT, calibration: NetFTCalibration | None = None,
                 buffer_size: int = 64, log: DatagramLog | None = None, local_host: str = "0.0.0.0",
                 on_record: Callable[[RdtRecord, NDArray[np.float64], float], None] | None = None) -> None:
        self.address = (_resolve(host), int(port))
        self.calibration = calibration
        self.log = log or DatagramLog(None)
        self.on_record = on_record
        self.stats = NetFTStats()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((local_host, 0))
        self._sock.settimeout(0.05)
        self._lock = threading.Lock()
        self._buffer = np.zeros((max(1, int(buffer_size)), 6))
        self._times = np.zeros(len(self._buffer))
        self._count = 0  # samples ever stored (faulty records' too: they must not vanish from an average)
        self._healthy = 0  # healthy records ever received
        self._last_sequence: int | None = None
        self._last_time = -np.inf  # monotonic time of the last in-order record (healthy or not)
        self._last_healthy_time = -np.inf
        self._last_record: RdtRecord | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.streaming = False

    # ------------------------------------------------------------------ commands
    def _send(self, command: int, count: int = 0) -> None:
        data = pack_request(command, count)
        self._sock.sendto(data, self.address)
        self.log.write(RDT, TX, data)
        self.stats.sent[command] = self.stats.sent.get(command, 0) + 1

    def start_streaming(self, sample_count: int = 0) -> None:
        """Start real-time streaming (0: until stopped) and the receive thread."""
        if self.calibration is None:
            raise NetFTError("no calibration: give counts per unit or fetch /netftapi2.xml first")
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._thread = threading.Thread(target=self._receive_loop, name="netft-rdt", daemon=True)
            self._thread.start()
        self._last_sequence = None
        self._send(CMD_START_REALTIME, sample_count)
        self.streaming = True

    def stop_streaming(self) -> None:
        """Tell the box to stop (the receive thread keeps draining until close)."""
        with contextlib.suppress(OSError):
            self._send(CMD_STOP, 0)
        self.streaming = False

    def set_software_bias(self) -> None:
        """Command the box's software bias (it zeroes its output at the current load)."""
        self._send(CMD_SET_SOFTWARE_BIAS, 0)

    def close(self) -> None:
        """Stop streaming, end the thread and close the socket."""
        if self.streaming:
            self.stop_streaming()
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self._sock.close()
        self.log.flush()

    # ------------------------------------------------------------------ receiving
    def _receive_loop(self) -> None:
        buffer = bytearray(2048)
        view = memoryview(buffer)
        while not self._stop.is_set():
            try:
                n, sender = self._sock.recvfrom_into(buffer)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                time.sleep(0.001)  # e.g. ICMP port unreachable surfaced as ECONNREFUSED
                continue
            t = time.monotonic()
            data = bytes(view[:n])
            self.log.write(RDT, RX, data, t)
            if sender[:2] != self.address:  # only the box's RDT port speaks for the box
                self.stats.foreign += 1
                continue
            self.handle_datagram(data, t)

    def handle_datagram(self, data: bytes, t: float) -> None:
        """Process one datagram (public so that a replay or a test can feed it)."""
        try:
            records = parse_records(data)
        except MalformedDatagram:
            self.stats.malformed += 1
            return
        calibration = self.calibration
        for record in records:
            with self._lock:
                if self._last_sequence is not None:
                    delta = sequence_delta(record.rdt_sequence, self._last_sequence)
                    if -REORDER_WINDOW < delta <= 0:
                        self.stats.late += 1
                        continue
                    if delta <= -REORDER_WINDOW or delta > MAX_GAP:
                        self.stats.resyncs += 1  # a restarted stream: follow it
                    elif delta > 1:
                        self.stats.gaps += 1
                        self.stats.missed += delta - 1
                self._last_sequence = record.rdt_sequence
                self._last_record = record
                self._last_time = t
                self.stats.received += 1
                self.stats.last_status = record.status
                wrench = calibration.to_si(record.counts) if calibration is not None else np.zeros(6)
                slot = self._count % len(self._buffer)
                self._buffer[slot] = wrench
                self._times[slot] = t
                self._count += 1
                if record.status != 0:
                    self.stats.faults += 1
                    self.stats.last_fault_status = record.status
                else:
                    self._healthy += 1
                    self._last_healthy_time = t
            if self.on_record is not None:
                self.on_record(record, wrench, t)

    # ------------------------------------------------------------------ reading
    @property
    def sample_count(self) -> int:
        """Samples stored so far (every in-order record, faulty ones included)."""
        return self._count

    @property
    def last_record(self) -> RdtRecord | None:
        return self._last_record

    @property
    def last_healthy_time(self) -> float:
        """Monotonic time of the last healthy record (-inf before the first)."""
        return self._last_healthy_time

    def age(self, now: float | None = None) -> float:
        """Seconds since the last in-order record (inf before the first)."""
        return (time.monotonic() if now is None else now) - self._last_time

    def healthy_age(self, now: float | None = None) -> float:
        """Seconds since the last healthy record."""
        return (time.monotonic() if now is None else now) - self._last_healthy_time

    def latest(self, n: int = 1, since: float | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The newest ``n`` samples (sensor frame, SI) and their times, oldest first.

        ``since``: only samples received at or after that monotonic time.
        """
        with self._lock:
            k = min(int(n), self._count, len(self._buffer))
            idx = [(self._count - k + i) % len(self._buffer) for i in range(k)]
            samples, times = self._buffer[idx].copy(), self._times[idx].copy()
        if since is not None:
            keep = times >= since
            samples, times = samples[keep], times[keep]
        return samples, times

    def wait_samples(self, count: int, timeout: float) -> bool:
        """Wait until ``count`` more healthy records arrived; False on timeout."""
        target = self._healthy + count
        deadline = time.monotonic() + timeout
        while self._healthy < target:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.001)
        return True
