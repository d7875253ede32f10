"""The foam pad's compliance follows its thickness and modulus."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import suction_gym  # noqa: F401  (registers the environments)
from agents.scripted import ScriptedTiltAgent
from suction_gym.config import ConfigError

ENV_ID = "suction_gym/BlockTilt-v0"
QUIET = {"ft_noise_std": [0.0, 0.0]}


def _foam_compression_and_angles(thickness: float) -> tuple[float, list[float]]:
    env = gym.make(ENV_ID, perturbation={"pad_thickness": thickness, **QUIET})
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    joint = mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_JOINT, "pad_sz")
    compression = -float(u.data.qpos[u.model.jnt_qposadr[joint]])
    agent = ScriptedTiltAgent()
    agent.reset(env)
    angles = []
    for _ in range(25):
        obs, _, terminated, _, info = env.step(agent.act(obs))
        angles.append(info["object_angle"])
        assert not terminated, info["failure"]
    return compression, angles


def test_an_8_mm_and_a_12_mm_pad_differ_as_foam_would() -> None:
    thin, thin_angles = _foam_compression_and_angles(0.008)
    thick, thick_angles = _foam_compression_and_angles(0.012)
    # the same preload compresses a linear-elastic layer in proportion to its thickness
    assert thin > 0.0 and thick / thin == pytest.approx(1.5, rel=0.1)
    assert abs(np.rad2deg(thin_angles[-1] - thick_angles[-1])) > 0.5, "the episodes differ"


def test_a_pad_needs_the_layer_built_at_construction() -> None:
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="pad"):
        env.reset(options={"perturbation": {"pad_thickness": 0.008}})
    env = gym.make(ENV_ID, randomize={"pad_thickness": [0.0, 0.01]})
    env.reset(seed=0)
    env.reset(options={"perturbation": {"pad_thickness": 0.008}})
