"""Test-wide set-up: headless rendering through EGL unless the caller chose a backend."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
