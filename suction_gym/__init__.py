"""suction_gym: a simulated suction cup tilts a block about its edge on a table.

``import suction_gym`` registers ``suction_gym/BlockTilt-v0`` (simulation) and
``suction_gym/BlockTiltReal-v0`` (the ABB + ATI rig, or its loopback twin) with Gymnasium.
"""

from __future__ import annotations

from suction_gym.rendering import select_gl_backend

# Before anything imports MuJoCo, which reads MUJOCO_GL once: on a machine without a display,
# EGL or else OSMesa (suction_gym/rendering.py); a MUJOCO_GL that is set is kept.
select_gl_backend()

from gymnasium.envs.registration import register, registry  # noqa: E402

from suction_gym.perturbations import Perturbation  # noqa: E402
from suction_gym.spaces import OBS_SLICES  # noqa: E402
from suction_gym.tasks import Task, TaskConfig  # noqa: E402

__version__ = "0.1.0"
__all__ = ["OBS_SLICES", "Perturbation", "Task", "TaskConfig"]

if "suction_gym/BlockTilt-v0" not in registry:
    register(
        id="suction_gym/BlockTilt-v0",
        entry_point="suction_gym.envs.factory:make_block_tilt",
    )
if "suction_gym/BlockTiltReal-v0" not in registry:
    register(
        id="suction_gym/BlockTiltReal-v0",
        entry_point="suction_gym.envs.factory:make_block_tilt_real",
    )
