"""MuJoCo's OpenGL backend for the machine: headless rendering without setting anything by hand.

On a machine without a display (no ``DISPLAY`` or ``WAYLAND_DISPLAY``) MuJoCo's default
backend, GLFW, cannot open a context: ``render_mode="rgb_array"`` raises
``mujoco.FatalError`` and a ``"human"`` window aborts the interpreter inside GLFW. So
when ``MUJOCO_GL`` is unset and no display exists, :func:`select_gl_backend` sets it to
the first offscreen backend whose library loads: EGL (``libEGL.so.1``; Debian/Ubuntu
package ``libegl1`` plus a driver, e.g. ``libegl-mesa0`` or the GPU vendor's), then
OSMesa (``libOSMesa.so``; package ``libosmesa6``, software rendering). A ``MUJOCO_GL``
the user set is never changed, and a machine with a display is left to GLFW.

When: ``import mujoco`` reads ``MUJOCO_GL`` once, to pick ``mujoco.GLContext``, and
Gymnasium's renderer reads it again when it creates its context. ``import suction_gym``
therefore selects the backend before it imports MuJoCo (which covers both), and the
environment checks again when it is built (which covers a program that imported MuJoCo
first: Gymnasium's renderer still follows the variable). :func:`check_render_mode` makes
``render_mode="human"`` without a display a clear error instead of GLFW's abort.
"""

from __future__ import annotations

import ctypes
import os
from collections.abc import Callable, Iterable, MutableMapping

#: Offscreen backends in the order tried, with the shared libraries that provide them.
HEADLESS_BACKENDS: dict[str, tuple[str, ...]] = {
    "egl": ("libEGL.so.1", "libEGL.so"),
    "osmesa": ("libOSMesa.so", "libOSMesa.so.8", "libOSMesa.so.6"),
}
#: What provides each backend (Debian/Ubuntu packages), for the error messages.
BACKEND_PACKAGES = {"egl": "libegl1 (with a driver: libegl-mesa0 or the GPU vendor's)", "osmesa": "libosmesa6"}


class RenderBackendError(RuntimeError):
    """No OpenGL backend can serve the requested render mode on this machine."""


def has_display(environ: MutableMapping[str, str] | None = None) -> bool:
    """Whether an X11 or Wayland display is there (``DISPLAY`` or ``WAYLAND_DISPLAY`` set)."""
    environ = os.environ if environ is None else environ
    return bool(environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))


def library_loads(names: Iterable[str]) -> bool:
    """Whether one of the shared libraries ``names`` loads (the dynamic loader's own search)."""
    for name in names:
        try:
            ctypes.CDLL(name)
        except OSError:
            continue
        return True
    return False


def headless_backend(available: Callable[[str], bool] | None = None) -> str | None:
    """The first offscreen backend (``"egl"``, then ``"osmesa"``) whose library loads; None if neither does."""
    available = available or (lambda backend: library_loads(HEADLESS_BACKENDS[backend]))
    for backend in HEADLESS_BACKENDS:
        if available(backend):
            return backend
    return None


def select_gl_backend(environ: MutableMapping[str, str] | None = None,
                      available: Callable[[str], bool] | None = None) -> str | None:
    """Set ``MUJOCO_GL`` for a machine without a display; return the backend in force (None: MuJoCo's default).

    Leaves a ``MUJOCO_GL`` that is set, and a machine with a display, alone. ``available``
    says whether a backend's library loads (default: try loading it).
    """
    environ = os.environ if environ is None else environ
    if environ.get("MUJOCO_GL"):
        return environ["MUJOCO_GL"]
    if has_display(environ):
        return None
    backend = headless_backend(available)
    if backend is not None:
        environ["MUJOCO_GL"] = backend
    return backend


def check_render_mode(render_mode: str | None, environ: MutableMapping[str, str] | None = None,
                      available: Callable[[str], bool] | None = None) -> None:
    """Make sure ``render_mode`` can work here before any renderer is created; a clear error if not.

    ``"human"`` needs a display; ``"rgb_array"`` / ``"depth_array"`` without a display need
    EGL or OSMesa (selected here if ``MUJOCO_GL`` is unset; ``available`` as in
    :func:`select_gl_backend`).
    """
    environ = os.environ if environ is None else environ
    if render_mode is None:
        return
    if render_mode == "human":
        if not has_display(environ):
            raise RenderBackendError(
                "render_mode='human' opens a window and needs a display, but neither DISPLAY nor WAYLAND_DISPLAY "
                "is set; on a headless machine use render_mode='rgb_array' (offscreen through EGL or OSMesa)")
        return
    if select_gl_backend(environ, available) is None and not has_display(environ):
        packages = ", ".join(f"{b}: {p}" for b, p in BACKEND_PACKAGES.items())
        raise RenderBackendError(
            f"render_mode={render_mode!r} on a machine without a display needs an offscreen OpenGL backend, and "
            f"neither libEGL nor libOSMesa loads; install one ({packages}) or set MUJOCO_GL")
