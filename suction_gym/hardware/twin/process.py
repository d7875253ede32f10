"""The twin in its own process: the rig's devices off the env's interpreter, as on a real rig.

A real controller and F/T box run on their own computers. A :class:`~.twin.Twin` started
in the env's process shares its interpreter lock with the env, the agent and the test:
while any of them holds the lock, the "devices" stop, and the twin's real-time
controller thread waits on a lock held by a normal-priority thread (priority inversion).
On a shared 2-core machine that made the wrist lag its set-points by tens of
millimetres and the F/T stream go stale, failures of the twin, not of the env.

:class:`TwinProcess` runs the twin in a child process (``SCHED_FIFO`` at the twin's
``realtime_priority`` where the OS allows, every device thread inheriting it) and
mirrors its Python interface through a pipe: ``twin.egm.replies``,
``twin.faults.egm_silence = True``, ``twin.robot_pose_task()`` and
``twin.faults.update(...)`` read, write and call the child's objects. Plain values
(numbers, strings, arrays, containers, frozen configs) come back as copies; any other
object comes back as a remote handle on it, so a mutation always reaches the twin.
"""

from __future__ import annotations

import dataclasses
import threading
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from suction_gym.hardware.config import RealRigConfig
from suction_gym.hardware.drivers.netutil import set_realtime, starting_child

_PLAIN = (bool, int, float, complex, str, bytes, type(None), np.ndarray, np.generic, list, tuple, dict, set, frozenset,
          deque, Path)


def _is_plain(value: Any) -> bool:
    """A value sent back by copy: data, or a frozen dataclass (a config); anything else stays remote."""
    if isinstance(value, _PLAIN):
        return True
    params = getattr(type(value), "__dataclass_params__", None)
    return dataclasses.is_dataclass(value) and params is not None and params.frozen


def _resolve(root: Any, path: tuple[str, ...]) -> Any:
    obj = root
    for name in path:
        obj = getattr(obj, name)
    return obj


def _serve(rig: RealRigConfig, log_dir: str | None, conn: Any) -> None:
    """The child: start the twin, report its ports, answer get/set/call requests until ``stop``."""
    from suction_gym.hardware.twin.twin import Twin

    scheduling = set_realtime(rig.twin.realtime_priority)  # device threads inherit it
    try:
        twin = Twin(rig, log_dir).start()
    except Exception as error:  # noqa: BLE001  (reported to the parent)
        conn.send(("error", f"{type(error).__name__}: {error}"))
        return
    conn.send(("ok", {"scheduling": scheduling}))
    try:
        while True:
            try:
                op, path, args, kwargs = conn.recv()
            except (EOFError, OSError):
                return  # the parent is gone
            if op == "stop":
                return
            try:
                if op == "get":
                    value = _resolve(twin, path)
                    if callable(value):
                        reply: tuple[str, Any] = ("callable", None)
                    else:
                        reply = ("value", value) if _is_plain(value) else ("object", None)
                elif op == "set":
                    setattr(_resolve(twin, path[:-1]), path[-1], args[0])
                    reply = ("value", None)
                else:  # call
                    result = _resolve(twin, path)(*args, **kwargs)
                    reply = ("value", result) if _is_plain(result) else (
                        "raise", TypeError(f"{'.'.join(path)}() returns an object that stays in the twin's process"))
            except Exception as error:  # noqa: BLE001  (re-raised in the parent)
                reply = ("raise", error)
            try:
                conn.send(reply)
            except Exception as error:  # noqa: BLE001  (an unpicklable value)
                conn.send(("raise", TypeError(f"twin value at {'.'.join(path)} cannot be sent: {error}")))
    finally:
        twin.stop()


class _Remote:
    """A handle on an object inside the twin's process (attribute reads, writes and calls go there)."""

    def __init__(self, owner: TwinProcess, path: tuple[str, ...]) -> None:
        object.__setattr__(self, "_owner", owner)
        object.__setattr__(self, "_path", path)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        return self._owner._get((*self._path, name))

    def __setattr__(self, name: str, value: Any) -> None:
        self._owner._request("set", (*self._path, name), (value,), {})

    def __repr__(self) -> str:
        return f"<twin object {'.'.join(self._path) or 'twin'} in process {self._owner.pid}>"


class TwinProcess:
    """A :class:`~.twin.Twin` in its own process with the same interface (see the module docstring).

    Args:
        rig: the rig config whose addresses the twin serves.
        log_dir: folder for the twin's datagram logs (None: no logs).
        start_timeout: s to wait for the child to come up.
    """

    def __init__(self, rig: RealRigConfig, log_dir: str | Path | None = None, start_timeout: float = 60.0) -> None:
        object.__setattr__(self, "_rig", rig)
        object.__setattr__(self, "_log_dir", str(log_dir) if log_dir is not None else None)
        object.__setattr__(self, "_start_timeout", start_timeout)
        object.__setattr__(self, "_lock", threading.Lock())
        object.__setattr__(self, "_conn", None)
        object.__setattr__(self, "_process", None)
        object.__setattr__(self, "scheduling", "")

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> TwinProcess:
        """Start the child and wait until the twin serves its ports."""
        import multiprocessing

        if self._process is not None:
            return self
        ctx = multiprocessing.get_context("spawn")
        parent, child = ctx.Pipe(duplex=True)
        process = ctx.Process(target=_serve, args=(self._rig, self._log_dir, child), name="twin", daemon=True)
        with starting_child():
            process.start()
        child.close()
        if not parent.poll(self._start_timeout):
            process.kill()
            raise RuntimeError(f"the twin process did not start within {self._start_timeout} s")
        status, detail = parent.recv()
        if status != "ok":
            process.join(5.0)
            raise RuntimeError(f"the twin process failed to start: {detail}")
        object.__setattr__(self, "_conn", parent)
        object.__setattr__(self, "_process", process)
        object.__setattr__(self, "scheduling", detail["scheduling"])
        return self

    def stop(self) -> None:
        """Stop the twin's devices and its process (idempotent)."""
        process, conn = self._process, self._conn
        if process is None:
            return
        with self._lock:
            try:
                conn.send(("stop", (), (), {}))
            except OSError:
                pass
            process.join(5.0)
            if process.is_alive():
                process.kill()
                process.join(1.0)
            conn.close()
        object.__setattr__(self, "_process", None)
        object.__setattr__(self, "_conn", None)

    def __enter__(self) -> TwinProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def pid(self) -> int | None:
        return None if self._process is None else self._process.pid

    @property
    def alive(self) -> bool:
        return self._process is not None and self._process.is_alive()

    # ------------------------------------------------------------------ the mirror
    def _request(self, op: str, path: tuple[str, ...], args: tuple[Any, ...], kwargs: dict[str, Any]) -> Any:
        if self._conn is None:
            raise RuntimeError("the twin process is not running (call start())")
        with self._lock:
            self._conn.send((op, path, args, kwargs))
            kind, value = self._conn.recv()
        if kind == "raise":
            raise value
        if kind == "callable":
            return lambda *a, **k: self._request("call", path, a, k)
        if kind == "object":
            return _Remote(self, path)
        return value

    def _get(self, path: tuple[str, ...]) -> Any:
        return self._request("get", path, (), {})

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return self._get((name,))

    def __setattr__(self, name: str, value: Any) -> None:
        self._request("set", (name,), (value,), {})
