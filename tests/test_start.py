"""The rig's start procedure as the env's reset (StartConfig "approach")."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import suction_gym  # noqa: F401  (registers the environments)
from suction_gym.config import ConfigError
from suction_gym.spaces import OBS_SLICES

ENV_ID = "suction_gym/BlockTilt-v0"
QUIET = {"ft_noise_std": [0.0, 0.0]}


@pytest.mark.parametrize("table_mm", [-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0])
def test_the_block_rests_on_the_table_at_the_first_step_for_every_table_error(table_mm: float) -> None:
    env = gym.make(ENV_ID, perturbation={"table_z_offset": 1e-3 * table_mm, **QUIET})
    obs, info = env.reset(seed=0)
    u = env.unwrapped
    assert info["sealed"] and info["failure"] is None
    # the sensor reads the preload (pushing reads Fz < 0), and the block has not moved
    assert -obs[OBS_SLICES["force"]][2] == pytest.approx(u.config.start.preload, abs=1.0)
    obs, _, _, _, info = env.step(np.zeros(6))
    assert abs(info["edge_lift"]) < 1e-4, "the pivot edge sits on the true table"
    assert min(info["edge_normal_forces"]) > 0.1, "both edge ends carry the block"
    assert abs(info["object_angle"]) < np.deg2rad(0.2)
    # the robot believed the nominal table: the contact was found where the table really is
    believed_z = u.task.initial_wrist_position[2]
    assert obs[OBS_SLICES["wrist_pos"]][2] - believed_z == pytest.approx(1e-3 * table_mm, abs=1.5e-3)


def test_a_lower_table_shows_up_as_a_lower_wrist_with_the_same_preload() -> None:
    z = {}
    for table in (-0.002, 0.0, 0.002):
        env = gym.make(ENV_ID, perturbation={"table_z_offset": table, **QUIET})
        obs, _ = env.reset(seed=0)
        z[table] = obs[OBS_SLICES["wrist_pos"]][2]
    assert z[-0.002] - z[0.0] == pytest.approx(-0.002, abs=2e-4)
    assert z[0.002] - z[0.0] == pytest.approx(0.002, abs=2e-4)


def test_the_point_finger_approaches_until_it_pushes_the_preload() -> None:
    env = gym.make(ENV_ID, effector="point_finger", perturbation={"table_z_offset": -0.002, **QUIET})
    obs, info = env.reset(seed=0)
    assert -obs[OBS_SLICES["force"]][2] == pytest.approx(env.unwrapped.config.start.preload, abs=1.0)
    assert abs(info["edge_lift"]) < 1e-4 and not info["sealed"]


def test_the_instant_start_is_kept_as_an_option_and_bad_start_settings_are_named() -> None:
    env = gym.make(ENV_ID, perturbation={"table_z_offset": -0.001, **QUIET}, start={"procedure": "instant"})
    obs, info = env.reset(seed=0)
    u = env.unwrapped
    # non-physical: the wrist at the believed start, the cup stretched by the error
    assert obs[OBS_SLICES["wrist_pos"]][2] == pytest.approx(u.task.initial_wrist_position[2], abs=1e-9)
    with pytest.raises(ConfigError, match="procedure"):
        gym.make(ENV_ID, start={"procedure": "teleport"})
    with pytest.raises(ConfigError, match="unknown key"):
        gym.make(ENV_ID, start={"preloads": 3.0})
    with pytest.raises(ConfigError, match="preload"):
        gym.make(ENV_ID, start={"preload": -1.0})


def test_a_smaller_preload_compresses_the_cup_less() -> None:
    heights = {}
    for preload in (2.0, 8.0):
        env = gym.make(ENV_ID, perturbation=QUIET, start={"preload": preload})
        obs, _ = env.reset(seed=0)
        heights[preload] = obs[OBS_SLICES["wrist_pos"]][2]
        assert -obs[OBS_SLICES["force"]][2] == pytest.approx(preload, abs=1.0)
    assert heights[8.0] < heights[2.0] - 2e-4
