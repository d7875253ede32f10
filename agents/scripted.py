"""A scripted baseline: move the wrist as if the cup were rigid, rotating about the edge.

It knows only the nominal task and the observations: at each step it places the wrist
where a rigid cup sealed on the block would be if the block stood at the next
reference angle about its nominal pivot edge, and commands the twist increment from
the observed wrist pose to there. No force feedback, no model of the cup: it is the
README's demo before the QP agent and a floor for the other agents.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from suction_gym.spaces import OBS_SLICES
from suction_gym.tasks import Task


def _rotation_y(angle: float) -> NDArray[np.float64]:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


class ScriptedTiltAgent:
    """Rigid-cup kinematic tilt about the nominal pivot edge.

    Args:
        press_depth: how far (m) the wrist is pushed into the block along the contact
            normal beyond the rigid-cup pose, to keep a small normal preload.
    """

    name = "scripted"

    def __init__(self, press_depth: float = 0.0005) -> None:
        self.press_depth = press_depth
        self.task: Task | None = None
        self.info: dict[str, Any] = {}

    def reset(self, env: Any) -> None:
        """Read the nominal task from the environment."""
        self.task = env.unwrapped.task

    def target_wrist_pose(self, angle: float) -> tuple[NDArray[np.float64], Rotation]:
        """Wrist pose in the task frame for a block tilted by ``angle`` about its pivot."""
        assert self.task is not None, "call reset(env) before act()"
        task = self.task
        a, _, h = task.block_size
        pivot = np.array([a / 2.0, 0.0, task.table_height])
        centre = np.array([0.0, 0.0, task.table_height + h / 2.0])
        rotation = _rotation_y(angle)
        contact = pivot + rotation @ (centre + task.contact_point_object - pivot)
        up = rotation @ np.array([0.0, 0.0, 1.0])
        wrist = contact + up * (task.contact_to_tool_distance - self.press_depth)
        wrist_rotation = Rotation.from_matrix(rotation) * Rotation.from_quat(
            np.roll(task.initial_wrist_quat, -1)
        )
        return wrist, wrist_rotation

    def act(self, obs: NDArray[np.float64]) -> NDArray[np.float32]:
        """The unit-scaled twist towards the next reference pose."""
        assert self.task is not None, "call reset(env) before act()"
        reference = float(obs[OBS_SLICES["reference"]][0])
        target_position, target_rotation = self.target_wrist_pose(reference)
        position = obs[OBS_SLICES["wrist_pos"]]
        rotation = Rotation.from_quat(np.roll(obs[OBS_SLICES["wrist_quat"]], -1))
        delta_rotation = (target_rotation * rotation.inv()).as_rotvec()
        twist = np.concatenate([target_position - position, delta_rotation])
        action = np.clip(twist / self.task.action_scale, -1.0, 1.0)
        self.info = {"target_angle": reference}
        return action.astype(np.float32)


def make_agent(model: str | None = None, **kwargs: Any) -> ScriptedTiltAgent:
    """Registry factory (``--agent scripted``); the scripted agent has no model, ``kwargs`` its constructor's."""
    if model is not None:
        raise ValueError("the scripted agent takes no --model")
    return ScriptedTiltAgent(**kwargs)
