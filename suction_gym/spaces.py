"""The observation layout shared by the simulated and the real-hardware environments."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

#: Named slices of the observation vector (see the environment's docstring).
OBS_SLICES: dict[str, slice] = {
    "wrist_pos": slice(0, 3),
    "wrist_quat": slice(3, 7),
    "wrench": slice(7, 13),
    "force": slice(7, 10),
    "torque": slice(10, 13),
    "reference": slice(13, 14),
    "phase": slice(14, 15),
}
OBSERVATION_SIZE = 15


def observation_space() -> spaces.Box:
    """The observation space: unbounded, float64, of :data:`OBSERVATION_SIZE` values."""
    return spaces.Box(-np.inf, np.inf, shape=(OBSERVATION_SIZE,), dtype=np.float64)


def action_space() -> spaces.Box:
    """The action space: a unit-scaled wrist twist increment."""
    return spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)


def checked_action(action: object) -> NDArray[np.float64]:
    """The action as float64 of shape (6,), or a ValueError before anything moves (shape, NaN, inf)."""
    array = np.asarray(action, dtype=np.float64)
    if array.shape != (6,):
        raise ValueError(f"action must have shape (6,), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"action must be finite, got {array.tolist()}")
    return array
