"""Headless rendering: the OpenGL backend chosen for a machine without a display, and clear errors."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

import suction_gym  # noqa: F401  (registers the environments)
from suction_gym.rendering import RenderBackendError, check_render_mode, headless_backend, select_gl_backend

ROOT = Path(__file__).resolve().parent.parent
ENV_ID = "suction_gym/BlockTilt-v0"


def _clean_env(**extra: str) -> dict[str, str]:
    """A child environment with no display and no MUJOCO_GL: a fresh headless machine's."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL",
                                                              "PYOPENGL_PLATFORM")}
    env["PYTHONPATH"] = str(ROOT)
    env.update(extra)
    return env


def _run(code: str, **extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], env=_clean_env(**extra), capture_output=True, text=True,
                          timeout=300, cwd=ROOT)


def test_egl_before_osmesa_and_a_set_variable_is_kept() -> None:
    assert select_gl_backend({}, available=lambda b: True) == "egl"
    environ: dict[str, str] = {}
    assert select_gl_backend(environ, available=lambda b: b == "osmesa") == "osmesa"
    assert environ == {"MUJOCO_GL": "osmesa"}
    assert select_gl_backend(environ := {}, available=lambda b: False) is None and environ == {}
    assert select_gl_backend(environ := {"MUJOCO_GL": "glfw"}, available=lambda b: True) == "glfw"
    assert environ == {"MUJOCO_GL": "glfw"}
    for display in ({"DISPLAY": ":0"}, {"WAYLAND_DISPLAY": "wayland-0"}):
        environ = dict(display)
        assert select_gl_backend(environ, available=lambda b: True) is None and environ == display


def test_import_selects_the_backend_on_a_headless_machine() -> None:
    """``import suction_gym`` sets MUJOCO_GL before MuJoCo loads, only when unset and without a display."""
    expected = headless_backend()
    assert expected is not None, "this machine has neither libEGL nor libOSMesa"
    # mujoco.GLContext is picked at ``import mujoco``: from the backend suction_gym chose
    code = "import os, suction_gym, mujoco; print(os.environ.get('MUJOCO_GL'), mujoco.GLContext.__module__)"
    assert _run(code).stdout.split() == [expected, f"mujoco.{expected}"]
    assert _run(code, MUJOCO_GL="osmesa").stdout.split()[0] == "osmesa"
    assert _run(code, DISPLAY=":99").stdout.split() == ["None", "mujoco.glfw"]


def test_rgb_array_renders_headless_without_setting_anything() -> None:
    code = ("import gymnasium as gym, suction_gym\n"
            "env = gym.make('suction_gym/BlockTilt-v0', render_mode='rgb_array', width=64, height=48)\n"
            "env.reset(seed=0)\n"
            "frame = env.render()\n"
            "print(frame.shape, int(frame.max()))\n"
            "env.close()\n")
    result = _run(code)
    assert result.returncode == 0, result.stderr[-2000:]
    shape, peak = result.stdout.strip().rsplit(" ", 1)
    assert shape == "(48, 64, 3)" and int(peak) > 0


def test_human_without_a_display_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RenderBackendError, match="render_mode='human' opens a window and needs a display"):
        gym.make(ENV_ID, render_mode="human")
    check_render_mode("human", {"DISPLAY": ":0"})  # a display: left to GLFW


def test_check_env_on_a_headless_machine_runs_with_skip_render_check() -> None:
    """The README's headless check: ``check_env(env.unwrapped, skip_render_check=True)``; without the skip the
    ``"human"`` mode it tries is a clear error, not GLFW's abort."""
    code = ("import gymnasium as gym, suction_gym\n"
            "from gymnasium.utils.env_checker import check_env\n"
            "env = gym.make('suction_gym/BlockTilt-v0')\n"
            "check_env(env.unwrapped, skip_render_check=True)\n"
            "print('checked')\n"
            "try:\n"
            "    check_env(env.unwrapped)\n"
            "except Exception as error:\n"
            "    print(type(error).__name__)\n")
    result = _run(code)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.split() == ["checked", "RenderBackendError"]


def test_no_offscreen_library_is_a_clear_error() -> None:
    environ: dict[str, str] = {}
    with pytest.raises(RenderBackendError, match="neither libEGL nor libOSMesa loads; install one .*libegl1"):
        check_render_mode("rgb_array", environ, available=lambda b: False)
    assert environ == {}
    check_render_mode("rgb_array", environ, available=lambda b: b == "osmesa")
    assert environ == {"MUJOCO_GL": "osmesa"}
